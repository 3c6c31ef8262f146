//! Piecewise-constant-velocity motion of a 2-D similarity (translation, rotation, scale).
//!
//! A [`Motion`] is a list of segments, each holding velocities for a duration; the last
//! segment holds forever. Integration is exact (closed form), so poses, and from them the
//! ground-truth flow, are exact at any time.
//!
//! Rotation and zoom act about the moving point `t` by default (an object spinning about
//! its own centre as it travels). A `steady` motion instead holds each segment's velocity
//! field `v + (z I + ω J) q` fixed in the parent frame: a camera with a fixed heading, whose
//! focus of expansion stays where it is in the image while it translates.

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
    /// Each segment's velocity field is fixed in the parent frame (rotation and zoom about
    /// the parent's origin, not about `t`): see the module docs.
    #[serde(default)]
    pub steady: bool,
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
            steady: false,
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
            if self.steady {
                // q' = e^{Kd} q + (∫_0^d e^{Ks} ds) v with K = z I + ω J, as complex numbers:
                // e^{κd} and (e^{κd} - 1) / κ for κ = z + iω (its series near κ = 0).
                let (kr, ki) = (seg.zoom * d, seg.angular * d);
                let m = kr.exp();
                let (er, ei) = (m * ki.cos(), m * ki.sin());
                let (ir, ii) = if kr.hypot(ki) < 1e-6 {
                    (d * (1.0 + kr / 2.0), d * ki / 2.0)
                } else {
                    let n = kr * kr + ki * ki;
                    let (ar, ai) = (er - 1.0, ei);
                    (d * (ar * kr + ai * ki) / n, d * (ai * kr - ar * ki) / n)
                };
                let (t, v) = (p.t, seg.velocity);
                p.t = [
                    er * t[0] - ei * t[1] + ir * v[0] - ii * v[1],
                    ei * t[0] + er * t[1] + ii * v[0] + ir * v[1],
                ];
            } else {
                p.t[0] += seg.velocity[0] * d;
                p.t[1] += seg.velocity[1] * d;
            }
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
            steady: false,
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

    /// Image velocity of the parent-frame point that sits at `q` at time `t`, by central
    /// differences of the pose.
    fn velocity_at(m: &Motion, t: f64, q: [f64; 2]) -> [f64; 2] {
        let h = 1e-5;
        let local = m.pose(t).invert(q);
        let (a, b) = (m.pose(t - h).apply(local), m.pose(t + h).apply(local));
        [(b[0] - a[0]) / (2.0 * h), (b[1] - a[1]) / (2.0 * h)]
    }

    #[test]
    fn a_steady_motion_holds_each_segments_velocity_field_in_the_parent_frame() {
        let segments = vec![
            Segment {
                duration: 0.4,
                velocity: [30.0, -10.0],
                angular: 0.7,
                zoom: 0.4,
            },
            Segment {
                duration: f64::INFINITY,
                velocity: [-20.0, 5.0],
                angular: 0.0,
                zoom: -0.3,
            },
        ];
        let steady = Motion {
            start: [4.0, -3.0],
            angle: 0.2,
            scale: 1.5,
            segments,
            steady: true,
        };
        let drifting = Motion {
            steady: false,
            ..steady.clone()
        };
        for t in [0.1, 0.3, 0.9, 2.5] {
            let s = steady.velocity(t);
            for q in [[0.0, 0.0], [10.0, -7.0], [-40.0, 25.0]] {
                // v + (z I + ω J) q, wherever the pose has got to.
                let want = [
                    s.velocity[0] + s.zoom * q[0] - s.angular * q[1],
                    s.velocity[1] + s.angular * q[0] + s.zoom * q[1],
                ];
                let got = velocity_at(&steady, t, q);
                assert!(
                    (got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4,
                    "t {t}, q {q:?}: {got:?} against {want:?}"
                );
                // The default motion turns and zooms about its moving point t instead.
                let p = drifting.pose(t).t;
                let d = [q[0] - p[0], q[1] - p[1]];
                let want = [
                    s.velocity[0] + s.zoom * d[0] - s.angular * d[1],
                    s.velocity[1] + s.angular * d[0] + s.zoom * d[1],
                ];
                let got = velocity_at(&drifting, t, q);
                assert!((got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4);
            }
        }
        // The two agree while no time has passed, and part once t has moved.
        assert_eq!(steady.pose(0.0), drifting.pose(0.0));
        assert!((steady.pose(2.5).t[0] - drifting.pose(2.5).t[0]).abs() > 1.0);
        // Without rotation and zoom a steady motion is the plain translation, and the
        // series near κ = 0 joins the closed form (the poses move by about 1e-6 between the
        // two κ, either side of the switch at |κ d| = 1e-6; the series' first-order term
        // alone is 6e-6).
        let pure = |zoom: f64, steady: bool| Motion {
            segments: vec![Segment {
                duration: f64::INFINITY,
                velocity: [12.0, -4.0],
                angular: zoom / 2.0,
                zoom,
            }],
            steady,
            ..Motion::still([1.0, 2.0])
        };
        assert_eq!(pure(0.0, true).pose(3.0), pure(0.0, false).pose(3.0));
        let (a, b) = (pure(8e-7, true).pose(1.0), pure(9e-7, true).pose(1.0));
        assert!((a.t[0] - b.t[0]).abs() < 2e-6 && (a.t[1] - b.t[1]).abs() < 2e-6);
    }
}
