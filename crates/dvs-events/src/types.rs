//! Plain data types: events, resolution, frames, flow fields, IMU samples.

use ndarray::Array2;

/// Sign of a brightness change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Polarity {
    /// Brightness decreased (stored as 0 or -1 by the formats).
    Off,
    /// Brightness increased (stored as 1 or +1).
    On,
}

impl Polarity {
    /// `true` for ON.
    #[inline]
    pub fn is_on(self) -> bool {
        matches!(self, Polarity::On)
    }
    /// +1 for ON, -1 for OFF.
    #[inline]
    pub fn sign(self) -> f32 {
        if self.is_on() { 1.0 } else { -1.0 }
    }
    #[inline]
    pub fn from_bool(on: bool) -> Self {
        if on { Polarity::On } else { Polarity::Off }
    }
}

/// One address event: time in microseconds, pixel, polarity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Event {
    /// Timestamp in microseconds (absolute or relative, as the source gives it).
    pub t: i64,
    pub x: u16,
    pub y: u16,
    pub polarity: Polarity,
}

/// Sensor size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Resolution {
    pub width: u16,
    pub height: u16,
}

impl Resolution {
    /// The DAVIS346 of MVSEC and of the recording in `shared/data`.
    pub const DAVIS346: Resolution = Resolution {
        width: 346,
        height: 260,
    };
    /// The longest sensor side a file may declare: 8192 px (the largest event sensors
    /// today are 1280 x 720). Readers refuse larger ones, so a corrupt size cannot make
    /// the per-pixel buffers of slicers and representations allocate gigabytes.
    pub const MAX_SIDE: u16 = 8192;
    pub const fn new(width: u16, height: u16) -> Self {
        Resolution { width, height }
    }
    /// A resolution read from a file: `None` unless both sides lie in `1..=MAX_SIDE`.
    pub fn checked(width: u64, height: u64) -> Option<Self> {
        let side = |v: u64| (1..=Self::MAX_SIDE as u64).contains(&v).then_some(v as u16);
        Some(Resolution::new(side(width)?, side(height)?))
    }
    /// Number of pixels.
    pub fn pixels(self) -> usize {
        self.width as usize * self.height as usize
    }
    /// Whether `(x, y)` is on the sensor.
    #[inline]
    pub fn contains(self, x: i64, y: i64) -> bool {
        x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64
    }
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} x {}", self.width, self.height)
    }
}

/// A gray (APS) frame with its timestamp.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Timestamp in microseconds. AEDAT 4 gives the exposure mid-point here when it has the
    /// exposure (see `exposure`); RPG and MVSEC give the frame's stamp as stored.
    pub t: i64,
    /// Exposure start and end in microseconds, where the format stores them.
    pub exposure: Option<(i64, i64)>,
    /// Pixels, shape (height, width), row-major.
    pub image: Array2<u8>,
}

impl Frame {
    pub fn resolution(&self) -> Resolution {
        let (h, w) = self.image.dim();
        Resolution::new(w as u16, h as u16)
    }
}

/// Dense optical flow: the displacement in pixels of each pixel over `[t0, t1]`
/// (MVSEC's `flow_dist` convention: a displacement, not a velocity).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowField {
    pub t0: i64,
    pub t1: i64,
    /// Horizontal displacement, shape (height, width).
    pub u: Array2<f32>,
    /// Vertical displacement, shape (height, width).
    pub v: Array2<f32>,
}

/// One inertial sample. Units are those of the source: AEDAT 4 and the RPG conversion of
/// the DAVIS recording use g and degrees per second; MVSEC uses m/s² and rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub t: i64,
    pub accel: [f32; 3],
    pub gyro: [f32; 3],
}
