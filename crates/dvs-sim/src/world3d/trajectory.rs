//! 6-DoF motion: a start pose and segments of constant body-frame twist, integrated in
//! closed form (each segment a screw motion, `Pose3::advance`), so the pose at any time is
//! exact and so is the ground-truth flow built from it.

use super::geometry::{Attitude, Pose3, V3};
use serde::{Deserialize, Serialize};

/// One stretch of constant velocity, in the moving frame's own axes (for a camera: x
/// right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Seconds this segment lasts; the last segment holds forever.
    pub duration: f64,
    /// Linear velocity, m/s.
    #[serde(default)]
    pub velocity: V3,
    /// Angular velocity, rad/s (right-handed about each axis: +y, down, turns right).
    #[serde(default)]
    pub angular: V3,
}

/// A pose over time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Start position in the parent frame, metres.
    #[serde(default)]
    pub position: V3,
    #[serde(default)]
    pub attitude: Attitude,
    #[serde(default)]
    pub segments: Vec<Twist>,
}

impl Trajectory {
    /// Still at `position`, oriented by `attitude`.
    pub fn still(position: V3, attitude: Attitude) -> Self {
        Trajectory {
            position,
            attitude,
            segments: Vec::new(),
        }
    }

    pub fn start(&self) -> Pose3 {
        Pose3 {
            r: self.attitude.rotation(),
            t: self.position,
        }
    }

    /// The pose at `t` seconds (before 0, the start pose).
    pub fn pose(&self, t: f64) -> Pose3 {
        let mut p = self.start();
        let mut left = t.max(0.0);
        let n = self.segments.len();
        for (i, s) in self.segments.iter().enumerate() {
            let d = if i + 1 == n {
                left
            } else {
                left.min(s.duration.max(0.0))
            };
            p = p.advance(s.velocity, s.angular, d);
            left -= d;
            if left <= 0.0 {
                break;
            }
        }
        p
    }

    /// The twist in force at `t` (zero when there are no segments).
    pub fn twist(&self, t: f64) -> Twist {
        let mut end = 0.0;
        let n = self.segments.len();
        for (i, s) in self.segments.iter().enumerate() {
            end += s.duration;
            if t < end || i + 1 == n {
                return *s;
            }
        }
        Twist {
            duration: f64::INFINITY,
            velocity: [0.0; 3],
            angular: [0.0; 3],
        }
    }
}
