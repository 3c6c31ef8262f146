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
    #[arg(long, default_value_t = asl::SlicerOptions::default().count)]
    pub count: usize,
    /// area-event-number: block side and events per block.
    #[arg(long, default_value_t = asl::SlicerOptions::default().area)]
    pub area: usize,
    #[arg(long, default_value_t = asl::SlicerOptions::default().area_k)]
    pub area_k: u32,
    /// adaptive / atsltd: similarity samples per confidence interval.
    #[arg(long, default_value_t = asl::SlicerOptions::default().samples)]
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
        let method = match method {
            SliceMethod::PerFrame => {
                if frame_times.len() < 2 {
                    bail!(
                        "per-frame slicing needs gray frames, and the recording has {}; choose \
                         another --method",
                        frame_times.len()
                    );
                }
                asl::Method::AtTimes
            }
            SliceMethod::ConstantTime => asl::Method::ConstantTime,
            SliceMethod::Motion => asl::Method::Motion,
            SliceMethod::ConstantCount => asl::Method::ConstantCount,
            SliceMethod::AreaEventNumber => asl::Method::AreaEventNumber,
            SliceMethod::Atsltd => asl::Method::Atsltd,
            SliceMethod::Adaptive => asl::Method::Adaptive,
        };
        let defaults = asl::SlicerOptions::default();
        let options = asl::SlicerOptions {
            interval_us,
            count: self.count,
            area: self.area,
            area_k: self.area_k,
            samples: self.samples,
            hash: match self.hash {
                HashChoice::Paper => asl::dct::HashConfig::default(),
                HashChoice::Phash => asl::dct::HashConfig::phash(),
            },
            displacement_px: self.displacement_px.unwrap_or(defaults.displacement_px),
            times: frame_times.to_vec(),
        };
        Ok(options.build(method, res)?)
    }
}
