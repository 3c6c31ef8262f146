//! The 3-D world: a pinhole camera on a 6-DoF trajectory through textured planes and
//! boxes at real depths, some of them moving on their own 6-DoF paths.
//!
//! - [`Scene3d`]: TOML data. [`Intrinsics`] in OpenCV's convention (pixel centres at
//!   integer coordinates); a [`Trajectory`] of constant body-frame twists per segment;
//!   [`Body`]s, each a [`Solid`] (a rectangle, or a box of six) with a procedural texture
//!   laid at `texel_m` metres per texel, a motion of its own, and optionally fixed to the
//!   camera (a car's hood). Rays that hit nothing see the sky, a constant.
//! - [`Renderer3d`]: per-pixel ray casting with mip-mapped, trilinear texture lookups
//!   sized by each pixel's exact footprint on the surface, and 4 x 4 supersampling at
//!   pixels whose neighbours see another face (occlusion edges, silhouettes); the depth
//!   map; ground-truth flow between any two times by projecting the 3-D point seen at
//!   `t0` into the image at `t1` (NaN when it leaves the view, falls behind the camera or
//!   is hidden at `t1`; sky points, at infinity, move by the rotation alone).
//! - [`presets`]: `room-flying`, `street-driving`, `rotation`, `speed-change-3d`.
//!
//! World frame: z up. A camera at zero attitude looks along +x, image x along -y.

pub mod geometry;
mod mip;
pub mod presets;
mod render;
pub mod trajectory;

pub use geometry::{Attitude, Pose3, V3};
pub use render::Renderer3d;
pub use trajectory::{Trajectory, Twist};

use crate::error::{Error, Result};
use crate::texture::Texture;
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics, pixels; `(cx, cy)` is the principal point with pixel centres at
/// integer coordinates (OpenCV, MVSEC's calibration files).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u16,
    pub height: u16,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// A DAVIS346 with MVSEC's focal length (about 226 px at 346 x 260), scaled to
    /// `width` x `height` by the smaller of the two ratios, principal point centred.
    pub fn davis346(width: u16, height: u16) -> Self {
        let k = (f64::from(width) / 346.0).min(f64::from(height) / 260.0);
        Intrinsics {
            width,
            height,
            fx: 226.0 * k,
            fy: 226.0 * k,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
        }
    }

    /// The camera-frame ray through pixel `(x, y)`, scaled to unit depth (z = 1).
    #[inline]
    pub fn ray(&self, x: f64, y: f64) -> V3 {
        [(x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0]
    }

    /// The pixel a camera-frame point projects to (`z > 0`).
    #[inline]
    pub fn project(&self, p: V3) -> [f64; 2] {
        [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ]
    }

    /// Whether a pixel coordinate lies on the sensor (pixel k covers `[k - 0.5, k + 0.5)`).
    #[inline]
    pub fn in_view(&self, p: [f64; 2]) -> bool {
        p[0] >= -0.5
            && p[1] >= -0.5
            && p[0] < f64::from(self.width) - 0.5
            && p[1] < f64::from(self.height) - 0.5
    }
}

/// A body's geometry in its local frame, centred on the origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Solid {
    /// A rectangle in the local x-y plane, `size` metres along x and y.
    Quad { size: [f64; 2] },
    /// A box, `size` metres along local x, y and z: six rectangles.
    Cuboid { size: V3 },
}

/// A textured body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub solid: Solid,
    pub texture: Texture,
    /// Metres per texel of the texture raster.
    pub texel_m: f64,
    /// The body's pose over time (in the world, or relative to the camera if `attached`).
    pub motion: Trajectory,
    /// Fixed to the camera: `motion` is then relative to the camera frame.
    #[serde(default)]
    pub attached: bool,
}

/// A whole 3-D scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene3d {
    pub camera: Intrinsics,
    /// Seeds the textures (the sensor has its own seed).
    pub seed: u64,
    /// Intensity in [0, 1] where a ray hits nothing.
    #[serde(default)]
    pub sky: f64,
    /// The camera's pose over time (camera frame to world).
    pub trajectory: Trajectory,
    #[serde(default)]
    pub bodies: Vec<Body>,
}

impl Scene3d {
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Toml(e.to_string()))
    }
    pub fn from_toml(s: &str) -> Result<Self> {
        let sc: Scene3d = toml::from_str(s).map_err(|e| Error::Toml(e.to_string()))?;
        sc.validate()?;
        Ok(sc)
    }

    /// Checks the camera, the sizes and the motions.
    pub fn validate(&self) -> Result<()> {
        let c = &self.camera;
        if c.width == 0 || c.height == 0 {
            return Err(Error::Scene(format!(
                "resolution {} x {} is empty",
                c.width, c.height
            )));
        }
        if !(c.fx.is_finite() && c.fx > 0.0 && c.fy.is_finite() && c.fy > 0.0) {
            return Err(Error::Scene(format!(
                "focal lengths must be > 0, got fx {} fy {}",
                c.fx, c.fy
            )));
        }
        if !(c.cx.is_finite() && c.cy.is_finite()) {
            return Err(Error::Scene("the principal point is not finite".into()));
        }
        if !(0.0..=1.0).contains(&self.sky) {
            return Err(Error::Scene(format!("sky {} is outside [0, 1]", self.sky)));
        }
        let motions =
            std::iter::once(&self.trajectory).chain(self.bodies.iter().map(|b| &b.motion));
        for (i, m) in motions.enumerate() {
            let finite = |v: &V3| v.iter().all(|x| x.is_finite());
            let a = &m.attitude;
            if !(finite(&m.position)
                && a.yaw.is_finite()
                && a.pitch.is_finite()
                && a.roll.is_finite())
            {
                return Err(Error::Scene(format!(
                    "motion {i} starts at a non-finite pose"
                )));
            }
            for (k, s) in m.segments.iter().enumerate() {
                if s.duration.is_nan()
                    || s.duration < 0.0
                    || !finite(&s.velocity)
                    || !finite(&s.angular)
                {
                    return Err(Error::Scene(format!(
                        "motion {i} segment {k}: duration must be >= 0 and velocities finite"
                    )));
                }
            }
        }
        for (i, b) in self.bodies.iter().enumerate() {
            let sizes: &[f64] = match &b.solid {
                Solid::Quad { size } => size,
                Solid::Cuboid { size } => size,
            };
            if sizes.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(Error::Scene(format!(
                    "body {i} has a degenerate size {:?}",
                    b.solid
                )));
            }
            if !(b.texel_m.is_finite() && b.texel_m > 0.0) {
                return Err(Error::Scene(format!(
                    "body {i}: texel_m must be > 0, got {}",
                    b.texel_m
                )));
            }
        }
        Ok(())
    }
}
