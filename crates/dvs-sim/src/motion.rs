//! Piecewise-constant-velocity motion of a 2-D similarity (translation, rotation, scale).
//!
//! A [`Motion`] is a list of segments, each holding velocities for a duration; the last
//! segment holds forever. Integration is exact (closed form), so poses, and from them the
//! ground-truth flow, are exact at any time.

use serde::{Deserialize, Serialize};

/// One stretch of constant velocities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Seconds this segment lasts.
    pub duration: f64,
    /// Translation velocity in pixels per second.
    #[serde(default)]
    pub velocity: [f64; 2],
    /// Angular velocity in rad/s (counter-clockwise in image coordinates, y down).
    #[serde(default)]
    pub angular: f64,
    /// Rate of log scale, 1/s (positive grows).
    #[serde(default)]
    pub zoom: f64,
}

/// A similarity: `world = t + s R(θ) local`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub t: [f64; 2],
    pub theta: f64,
    pub scale: f64,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        t: [0.0, 0.0],
        theta: 0.0,
        scale: 1.0,
    };
    /// Maps a local point to the parent frame.
    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [
            self.t[0] + self.scale * (c * p[0] - s * p[1]),
            self.t[1] + self.scale * (s * p[0] + c * p[1]),
        ]
    }
    /// Maps a parent-frame point to local coordinates.
    #[inline]
    pub fn invert(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (q[0] - self.t[0], q[1] - self.t[1]);
        [
            (c * dx + s * dy) / self.scale,
            (-s * dx + c * dy) / self.scale,
        ]
    }
}

/// A 2-D affine map `q = [a b; c d] p + t`, precomputed once per render so the per-pixel
/// work is four multiply-adds (no trigonometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    pub m: [f64; 4],
    pub t: [f64; 2],
}

impl Affine {
    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.m[0] * p[0] + self.m[1] * p[1] + self.t[0],
            self.m[2] * p[0] + self.m[3] * p[1] + self.t[1],
        ]
    }
    /// `self ∘ other`: apply `other` first.
    pub fn then_after(&self, o: &Affine) -> Affine {
        let m = &self.m;
        Affine {
            m: [
                m[0] * o.m[0] + m[1] * o.m[2],
                m[0] * o.m[1] + m[1] * o.m[3],
                m[2] * o.m[0] + m[3] * o.m[2],
                m[2] * o.m[1] + m[3] * o.m[3],
            ],
            t: self.apply(o.t),
        }
    }
}

impl Pose {
    /// The map local → parent as an affine.
    pub fn forward_affine(&self) -> Affine {
        let (s, c) = self.theta.sin_cos();
        Affine {
            m: [
                self.scale * c,
                -self.scale * s,
                self.scale * s,
                self.scale * c,
            ],
            t: self.t,
        }
    }
    /// The map parent → local as an affine.
    pub fn inverse_affine(&self) -> Affine {
        let (s, c) = self.theta.sin_cos();
        let k = 1.0 / self.scale;
        let m = [k * c, k * s, -k * s, k * c];
        Affine {
            m,
            t: [
                -(m[0] * self.t[0] + m[1] * self.t[1]),
                -(m[2] * self.t[0] + m[3] * self.t[1]),
            ],
        }
    }
}

/// Motion: an initial pose and velocity segments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Initial position (pixels), angle (rad) and scale.
    #[serde(default)]
    pub start: [f64; 2],
    #[serde(default)]
    pub angle: f64,
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub segments: Vec<Segment>,
}

fn one() -> f64 {
    1.0
}

impl Default for Motion {
    /// Still, at the origin, unrotated, scale 1.
    fn default() -> Self {
        Motion::still([0.0, 0.0])
    }
}

impl Motion {
    /// A still motion at `start`.
    pub fn still(start: [f64; 2]) -> Self {
        Motion {
            start,
            angle: 0.0,
            scale: 1.0,
            segments: Vec::new(),
        }
    }
    /// Constant velocity from `start`.
    pub fn linear(start: [f64; 2], velocity: [f64; 2]) -> Self {
        Motion {
            segments: vec![Segment {
                duration: f64::INFINITY,
                velocity,
                angular: 0.0,
                zoom: 0.0,
            }],
            ..Motion::still(start)
        }
    }

    /// Pose at time `t` seconds (t < 0 is treated as 0).
    pub fn pose(&self, t: f64) -> Pose {
        let mut p = Pose {
            t: self.start,
            theta: self.angle,
            scale: self.scale,
        };
        let mut left = t.max(0.0);
        let mut log_s = self.scale.ln();
        let n = self.segments.len();
        for (i, seg) in self.segments.iter().enumerate() {
            let d = if i + 1 == n {
                left
            } else {
                left.min(seg.duration.max(0.0))
            };
            p.t[0] += seg.velocity[0] * d;
            p.t[1] += seg.velocity[1] * d;
            p.theta += seg.angular * d;
            log_s += seg.zoom * d;
            left -= d;
            if left <= 0.0 {
                break;
            }
        }
        p.scale = log_s.exp();
        p
    }

    /// Velocities in force at time `t`.
    pub fn velocity(&self, t: f64) -> Segment {
        let mut acc = 0.0;
        let n = self.segments.len();
        for (i, seg) in self.segments.iter().enumerate() {
            acc += seg.duration;
            if t < acc || i + 1 == n {
                return *seg;
            }
        }
        Segment {
            duration: f64::INFINITY,
            velocity: [0.0; 2],
            angular: 0.0,
            zoom: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piecewise_integration_is_exact() {
        let m = Motion {
            start: [10.0, 20.0],
            angle: 0.0,
            scale: 1.0,
            segments: vec![
                Segment {
                    duration: 0.5,
                    velocity: [100.0, 0.0],
                    angular: 1.0,
                    zoom: 0.0,
                },
                Segment {
                    duration: 0.5,
                    velocity: [0.0, -50.0],
                    angular: 0.0,
                    zoom: 2.0f64.ln(),
                },
            ],
        };
        let p = m.pose(0.75);
        assert!((p.t[0] - 60.0).abs() < 1e-12 && (p.t[1] - 7.5).abs() < 1e-12);
        assert!((p.theta - 0.5).abs() < 1e-12);
        assert!((p.scale - 2.0f64.powf(0.25)).abs() < 1e-12);
        // The last segment holds.
        let q = m.pose(2.0);
        assert!((q.t[1] - (20.0 - 50.0 * 1.5)).abs() < 1e-9);
        let x = [3.0, -4.0];
        let back = p.invert(p.apply(x));
        assert!((back[0] - x[0]).abs() < 1e-12 && (back[1] - x[1]).abs() < 1e-12);
    }
}
