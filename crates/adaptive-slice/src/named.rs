//! Slicers by name, with the options and defaults that `spikeflow slice` and the Python
//! package share.

use crate::dct::HashConfig;
use crate::{
    Adaptive, AdaptiveConfig, AreaEventNumber, AtTimes, Atsltd, AtsltdConfig, ConstantCount,
    ConstantTime, Error, Motion, MotionConfig, Result, Slicer,
};
use dvs_events::Resolution;

/// A slicing method, by the name the command line and Python give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    ConstantTime,
    ConstantCount,
    AreaEventNumber,
    Adaptive,
    Atsltd,
    Motion,
    AtTimes,
}

impl Method {
    pub const ALL: [Method; 7] = [
        Method::ConstantTime,
        Method::ConstantCount,
        Method::AreaEventNumber,
        Method::Adaptive,
        Method::Atsltd,
        Method::Motion,
        Method::AtTimes,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::ConstantTime => "constant-time",
            Method::ConstantCount => "constant-count",
            Method::AreaEventNumber => "area-event-number",
            Method::Adaptive => "adaptive",
            Method::Atsltd => "atsltd",
            Method::Motion => "motion",
            Method::AtTimes => "at-times",
        }
    }

    /// The method called `name`; the error lists them all.
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|m| m.name()).collect();
                Error::Config(format!(
                    "unknown slicing method {name:?}; expected one of {}",
                    names.join(", ")
                ))
            })
    }

    /// The fields of [`SlicerOptions`] the method reads.
    pub fn options(self) -> &'static [&'static str] {
        match self {
            Method::ConstantTime => &["interval_us"],
            Method::ConstantCount => &["count"],
            Method::AreaEventNumber => &["area", "area_k"],
            Method::Adaptive => &["samples", "hash"],
            Method::Atsltd => &["samples"],
            Method::Motion => &["displacement_px"],
            Method::AtTimes => &["times"],
        }
    }
}

/// The options of every method, each reading its own ([`Method::options`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SlicerOptions {
    /// constant-time: interval in µs.
    pub interval_us: i64,
    /// constant-count: events per slice.
    pub count: usize,
    /// area-event-number: block side, and events per block.
    pub area: usize,
    pub area_k: u32,
    /// adaptive / atsltd: similarity samples per confidence interval.
    pub samples: usize,
    /// adaptive: the hash reading.
    pub hash: HashConfig,
    /// motion: pixels the median edge moves per slice.
    pub displacement_px: f64,
    /// at-times: slice boundaries in µs, increasing.
    pub times: Vec<i64>,
}

impl Default for SlicerOptions {
    fn default() -> Self {
        SlicerOptions {
            interval_us: 10_000,
            count: 5_000,
            area: 32,
            area_k: 700,
            samples: 10,
            hash: HashConfig::default(),
            displacement_px: 1.0,
            times: Vec::new(),
        }
    }
}

impl SlicerOptions {
    /// The slicer `method` names, for a sensor of `res`.
    pub fn build(&self, method: Method, res: Resolution) -> Result<Box<dyn Slicer + Send>> {
        Ok(match method {
            Method::ConstantTime => Box::new(ConstantTime::new(self.interval_us)?),
            Method::ConstantCount => Box::new(ConstantCount::new(self.count)?),
            Method::AreaEventNumber => Box::new(AreaEventNumber::new(res, self.area, self.area_k)?),
            Method::Adaptive => Box::new(Adaptive::new(
                res,
                AdaptiveConfig {
                    samples: self.samples,
                    hash: self.hash,
                    ..Default::default()
                },
            )?),
            Method::Atsltd => Box::new(Atsltd::new(
                res,
                AtsltdConfig {
                    samples: self.samples,
                    ..Default::default()
                },
            )?),
            Method::Motion => Box::new(Motion::new(
                res,
                MotionConfig {
                    displacement_px: self.displacement_px,
                    ..Default::default()
                },
            )?),
            Method::AtTimes => Box::new(AtTimes::new(self.times.clone())?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_parses_by_its_name_and_builds() {
        let opts = SlicerOptions {
            times: vec![0, 100],
            ..Default::default()
        };
        for m in Method::ALL {
            assert_eq!(Method::parse(m.name()).unwrap(), m);
            let s = opts.build(m, Resolution::new(64, 48)).unwrap();
            assert!(!s.name().is_empty());
        }
        assert!(
            Method::parse("sideways")
                .unwrap_err()
                .to_string()
                .contains("at-times")
        );
    }
}
