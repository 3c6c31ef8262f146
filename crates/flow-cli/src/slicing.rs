//! The slicer options `slice` and `infer` share, and the slicers they build.

use adaptive_slice as asl;
use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use dvs_events::Resolution;

#[derive(Clone, Copy, PartialEq, Eq, Debug, ValueEnum)]
pub enum SliceMethod {
    /// One slice per gray-frame interval (needs frames).
    PerFrame,
    Adaptive,
    ConstantTime,
    ConstantCount,
    AreaEventNumber,
    Atsltd,
    /// Ours: slices as long as the median edge takes to move --displacement-px pixels.
    Motion,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum HashChoice {
    /// The slicing paper: highest-frequency 8 x 8 block at full resolution.
    Paper,
    /// Classic pHash: lowest frequencies of a 32 x 32 grid.
    Phash,
}

#[derive(Args, Clone)]
pub struct SlicerArgs {
    /// How to cut the stream (`slice`: adaptive unless given; `infer`: the checkpoint's).
    #[arg(long, value_enum)]
    pub method: Option<SliceMethod>,
    /// constant-time: interval in µs (`slice`: 10,000 unless given; `infer`: the
    /// checkpoint's, or 33,333, the training frame interval, for a per-frame network on
    /// a recording without frames).
    #[arg(long)]
    pub interval_us: Option<i64>,
    /// constant-count: events per slice.
    #[arg(long, default_value_t = 5_000)]
    pub count: usize,
    /// area-event-number: block side and events per block.
    #[arg(long, default_value_t = 32)]
    pub area: usize,
    #[arg(long, default_value_t = 700)]
    pub area_k: u32,
    /// adaptive / atsltd: similarity samples per confidence interval.
    #[arg(long, default_value_t = 10)]
    pub samples: usize,
    /// adaptive: the hash reading.
    #[arg(long, value_enum, default_value = "paper")]
    pub hash: HashChoice,
    /// motion: pixels the median edge moves per slice (`infer`: the checkpoint's, else 1).
    #[arg(long)]
    pub displacement_px: Option<f64>,
}

impl SlicerArgs {
    /// The slicer `method` names for a sensor of `res`; per-frame slicing cuts at
    /// `frame_times`, constant time at `interval_us`.
    pub fn build(
        &self,
        method: SliceMethod,
        res: Resolution,
        frame_times: &[i64],
        interval_us: i64,
    ) -> Result<Box<dyn asl::Slicer>> {
        Ok(match method {
            SliceMethod::PerFrame => {
                if frame_times.len() < 2 {
                    bail!(
                        "per-frame slicing needs gray frames, and the recording has {}; choose \
                         another --method",
                        frame_times.len()
                    );
                }
                Box::new(asl::AtTimes::new(frame_times.to_vec())?)
            }
            SliceMethod::ConstantTime => Box::new(asl::ConstantTime::new(interval_us)?),
            SliceMethod::Motion => Box::new(asl::Motion::new(
                res,
                asl::MotionConfig {
                    displacement_px: self.displacement_px.unwrap_or(1.0),
                    ..Default::default()
                },
            )?),
            SliceMethod::ConstantCount => Box::new(asl::ConstantCount::new(self.count)?),
            SliceMethod::AreaEventNumber => {
                Box::new(asl::AreaEventNumber::new(res, self.area, self.area_k)?)
            }
            SliceMethod::Atsltd => Box::new(asl::Atsltd::new(
                res,
                asl::AtsltdConfig {
                    samples: self.samples,
                    ..Default::default()
                },
            )?),
            SliceMethod::Adaptive => {
                let hash = match self.hash {
                    HashChoice::Paper => asl::dct::HashConfig::default(),
                    HashChoice::Phash => asl::dct::HashConfig {
                        block: asl::dct::Block::Lowest,
                        grid: Some(32),
                    },
                };
                Box::new(asl::Adaptive::new(
                    res,
                    asl::AdaptiveConfig {
                        samples: self.samples,
                        hash,
                        ..Default::default()
                    },
                )?)
            }
        })
    }
}
