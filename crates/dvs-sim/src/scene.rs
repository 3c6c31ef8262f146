//! Scenes as data: a textured background seen by a moving camera, and textured shapes
//! with their own motion and depth order. Serialisable to TOML.

use crate::error::{Error, Result};
use crate::motion::Motion;
use crate::texture::Texture;
use serde::{Deserialize, Serialize};

/// An object's outline in its local frame (pixels, origin at the object's centre).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Shape {
    Ellipse {
        rx: f64,
        ry: f64,
    },
    Rectangle {
        width: f64,
        height: f64,
    },
    /// Vertices in order (either winding).
    Polygon {
        points: Vec<[f64; 2]>,
    },
}

impl Shape {
    /// Signed distance in local pixels, negative inside (approximate for ellipses near
    /// the rim, exact for rectangles and polygons).
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        match self {
            Shape::Ellipse { rx, ry } => {
                let (u, v) = (p[0] / rx, p[1] / ry);
                let f = u * u + v * v - 1.0;
                let g = 2.0 * ((u / rx).powi(2) + (v / ry).powi(2)).sqrt();
                if g < 1e-12 { -rx.min(*ry) } else { f / g }
            }
            Shape::Rectangle { width, height } => {
                let dx = p[0].abs() - width / 2.0;
                let dy = p[1].abs() - height / 2.0;
                let out = (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt();
                out + dx.max(dy).min(0.0)
            }
            Shape::Polygon { points } => {
                let n = points.len();
                let mut d2 = f64::INFINITY;
                let mut inside = false;
                for i in 0..n {
                    let a = points[i];
                    let b = points[(i + 1) % n];
                    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                    let (wx, wy) = (p[0] - a[0], p[1] - a[1]);
                    let h = ((wx * ex + wy * ey) / (ex * ex + ey * ey).max(1e-12)).clamp(0.0, 1.0);
                    d2 = d2.min((wx - ex * h).powi(2) + (wy - ey * h).powi(2));
                    if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) * ex / ey {
                        inside = !inside;
                    }
                }
                if inside { -d2.sqrt() } else { d2.sqrt() }
            }
        }
    }

    /// Radius of a circle around the local origin containing the shape.
    pub fn bound(&self) -> f64 {
        match self {
            Shape::Ellipse { rx, ry } => rx.max(*ry),
            Shape::Rectangle { width, height } => 0.5 * (width * width + height * height).sqrt(),
            Shape::Polygon { points } => {
                points.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max)
            }
        }
    }
}

/// A foreground object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    pub shape: Shape,
    pub texture: Texture,
    pub motion: Motion,
    /// Smaller is nearer: nearer objects hide farther ones.
    #[serde(default)]
    pub depth: f64,
    /// Seconds `[appear, disappear)` the object exists; always when absent.
    #[serde(default)]
    pub visible: Option<[f64; 2]>,
}

impl Object {
    pub fn visible_at(&self, t: f64) -> bool {
        self.visible.is_none_or(|[a, b]| t >= a && t < b)
    }
}

/// A whole scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub width: u16,
    pub height: u16,
    /// Seeds the textures (the sensor has its own seed).
    pub seed: u64,
    pub background: Texture,
    /// Camera motion: the image is `c + t + s R(θ) (world - c)`, `c` the image centre, so
    /// rotation and zoom act about the optical axis.
    #[serde(default)]
    pub camera: Motion,
    #[serde(default)]
    pub objects: Vec<Object>,
}

impl Scene {
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Toml(e.to_string()))
    }
    pub fn from_toml(s: &str) -> Result<Self> {
        let sc: Scene = toml::from_str(s).map_err(|e| Error::Toml(e.to_string()))?;
        sc.validate()?;
        Ok(sc)
    }
    /// Checks sizes, scales and shapes.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::Scene(format!(
                "resolution {} x {} is empty",
                self.width, self.height
            )));
        }
        let motions = std::iter::once(&self.camera).chain(self.objects.iter().map(|o| &o.motion));
        for (i, m) in motions.enumerate() {
            if !(m.scale.is_finite() && m.scale > 0.0) {
                return Err(Error::Scene(format!(
                    "motion {i} has scale {}, must be > 0",
                    m.scale
                )));
            }
            if m.segments
                .iter()
                .any(|s| s.duration.is_nan() || s.duration < 0.0)
            {
                return Err(Error::Scene(format!(
                    "motion {i} has a negative or NaN segment duration"
                )));
            }
        }
        for (i, o) in self.objects.iter().enumerate() {
            let ok = match &o.shape {
                Shape::Ellipse { rx, ry } => *rx > 0.0 && *ry > 0.0,
                Shape::Rectangle { width, height } => *width > 0.0 && *height > 0.0,
                Shape::Polygon { points } => points.len() >= 3,
            };
            if !ok {
                return Err(Error::Scene(format!(
                    "object {i} has a degenerate shape {:?}",
                    o.shape
                )));
            }
        }
        Ok(())
    }
}
