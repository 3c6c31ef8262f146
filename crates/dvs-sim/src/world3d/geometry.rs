//! 3-D vectors, rotations and rigid poses, with the SE(3) exponential that integrates a
//! constant twist in closed form.

use serde::{Deserialize, Serialize};

/// A 3-vector (metres, or a direction).
pub type V3 = [f64; 3];

#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn scale(a: V3, k: f64) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// A rotation matrix, row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rot(pub [[f64; 3]; 3]);

impl Rot {
    pub const IDENTITY: Rot = Rot([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    #[inline]
    pub fn apply(&self, v: V3) -> V3 {
        let m = &self.0;
        [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
    }
    /// `Rᵀ v`, the inverse rotation.
    #[inline]
    pub fn apply_t(&self, v: V3) -> V3 {
        let m = &self.0;
        [
            m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
            m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
            m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
        ]
    }
    pub fn transpose(&self) -> Rot {
        let m = &self.0;
        Rot([0, 1, 2].map(|i| [m[0][i], m[1][i], m[2][i]]))
    }
    /// `self · o`.
    pub fn mul(&self, o: &Rot) -> Rot {
        let ot = o.transpose();
        Rot([0, 1, 2].map(|i| [0, 1, 2].map(|j| dot(self.0[i], ot.0[j]))))
    }
    /// Rodrigues: the rotation by `|w|` radians about `w`.
    pub fn exp(w: V3) -> Rot {
        let (a, b, _) = exp_coefficients(norm(w));
        let k = skew(w);
        let k2 = k.mul(&k);
        Rot([0, 1, 2].map(|i| {
            [0, 1, 2].map(|j| f64::from(u8::from(i == j)) + a * k.0[i][j] + b * k2.0[i][j])
        }))
    }
    /// The rotation whose columns are `x`, `y`, `z` (the frame's axes in the parent frame).
    pub fn from_columns(x: V3, y: V3, z: V3) -> Rot {
        Rot([[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]])
    }
    pub fn column(&self, j: usize) -> V3 {
        [self.0[0][j], self.0[1][j], self.0[2][j]]
    }
}

/// The cross-product matrix `[w]×` (not a rotation; the type holds any 3 x 3 here).
fn skew(w: V3) -> Rot {
    Rot([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
}

/// `sin θ / θ`, `(1 - cos θ) / θ²` and `(θ - sin θ) / θ³`, by their series near 0.
fn exp_coefficients(theta: f64) -> (f64, f64, f64) {
    if theta < 1e-4 {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let (s, c) = theta.sin_cos();
        (
            s / theta,
            (1.0 - c) / (theta * theta),
            (theta - s) / (theta * theta * theta),
        )
    }
}

/// A rigid pose, local frame to parent frame: `X_parent = R X_local + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose3 {
    pub r: Rot,
    pub t: V3,
}

impl Pose3 {
    pub const IDENTITY: Pose3 = Pose3 {
        r: Rot::IDENTITY,
        t: [0.0; 3],
    };
    #[inline]
    pub fn apply(&self, p: V3) -> V3 {
        add(self.r.apply(p), self.t)
    }
    /// The local point that maps to the parent point `q`.
    #[inline]
    pub fn invert(&self, q: V3) -> V3 {
        self.r.apply_t(sub(q, self.t))
    }
    /// `self ∘ o`: apply `o` first (o's parent is self's local frame).
    pub fn compose(&self, o: &Pose3) -> Pose3 {
        Pose3 {
            r: self.r.mul(&o.r),
            t: self.apply(o.t),
        }
    }
    pub fn inverse(&self) -> Pose3 {
        let rt = self.r.transpose();
        Pose3 {
            r: rt,
            t: scale(rt.apply(self.t), -1.0),
        }
    }
    /// The pose after holding the body-frame twist (`v` m/s, `w` rad/s, both in the local
    /// frame) for `dt` seconds: `self · Exp(dt ξ)`, exact (a screw motion).
    pub fn advance(&self, v: V3, w: V3, dt: f64) -> Pose3 {
        let (w, v) = (scale(w, dt), scale(v, dt));
        let (_, b, c) = exp_coefficients(norm(w));
        let k = skew(w);
        let kv = k.apply(v);
        let k2v = k.apply(kv);
        let step = Pose3 {
            r: Rot::exp(w),
            t: [0, 1, 2].map(|i| v[i] + b * kv[i] + c * k2v[i]),
        };
        self.compose(&step)
    }
}

/// An orientation as yaw, pitch and roll (radians) of a camera in a z-up world: at zero
/// the camera looks along world +x with its image x axis along world -y and its image y
/// axis (down) along world -z. Yaw turns left about world z, pitch raises the optical axis,
/// roll turns the image clockwise about it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Attitude {
    #[serde(default)]
    pub yaw: f64,
    #[serde(default)]
    pub pitch: f64,
    #[serde(default)]
    pub roll: f64,
}

impl Attitude {
    /// Camera frame (x right, y down, z forward) to world frame.
    pub fn rotation(&self) -> Rot {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        // The optical axis, then the right and down axes before roll.
        let fwd = [cp * cy, cp * sy, sp];
        let right0 = [sy, -cy, 0.0];
        let down0 = cross(fwd, right0);
        let (sr, cr) = self.roll.sin_cos();
        let right = add(scale(right0, cr), scale(down0, sr));
        let down = add(scale(down0, cr), scale(right0, -sr));
        Rot::from_columns(right, down, fwd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: V3, b: V3, tol: f64) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < tol)
    }

    #[test]
    fn rodrigues_and_the_screw_integrate_like_small_steps() {
        let p = Pose3 {
            r: Attitude {
                yaw: 0.3,
                pitch: -0.2,
                roll: 0.1,
            }
            .rotation(),
            t: [1.0, 2.0, 3.0],
        };
        let (v, w) = ([0.5, -0.2, 2.0], [0.3, -0.7, 0.2]);
        let exact = p.advance(v, w, 1.5);
        let mut q = p;
        for _ in 0..15000 {
            q = q.advance(v, w, 1e-4);
        }
        assert!(close(exact.t, q.t, 1e-9));
        for j in 0..3 {
            assert!(close(exact.r.column(j), q.r.column(j), 1e-9));
        }
        // A small step is a step along the twist.
        let s = p.advance(v, w, 1e-6);
        assert!(close(sub(s.t, p.t), scale(p.r.apply(v), 1e-6), 1e-12));
        let x = [0.3, -1.0, 4.0];
        assert!(close(p.invert(p.apply(x)), x, 1e-12));
        assert!(close(p.inverse().apply(p.apply(x)), x, 1e-12));
    }

    #[test]
    fn attitude_zero_looks_along_x_and_is_orthonormal() {
        let r = Attitude::default().rotation();
        assert!(close(r.apply([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], 1e-15));
        assert!(close(r.apply([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], 1e-15));
        assert!(close(r.apply([0.0, 1.0, 0.0]), [0.0, 0.0, -1.0], 1e-15));
        let r = Attitude {
            yaw: 1.0,
            pitch: 0.4,
            roll: -0.3,
        }
        .rotation();
        let rr = r.mul(&r.transpose());
        for i in 0..3 {
            assert!(close(rr.0[i], Rot::IDENTITY.0[i], 1e-12));
        }
        // Pitch raises the optical axis.
        assert!(r.apply([0.0, 0.0, 1.0])[2] > 0.0);
    }
}
