//! Either kind of scene behind one interface: the sensor model, the outputs and the
//! callers render, ask for flow and read the scene back without knowing which it is.

use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::scene::Scene;
use crate::world3d::{Renderer3d, Scene3d};
use dvs_events::{FlowField, Resolution};
use ndarray::Array2;

/// A renderable scene: 2-D (similarity motions of flat textures) or 3-D (a pinhole camera
/// among textured planes and boxes).
#[derive(Debug, Clone)]
pub enum World {
    Flat(Renderer),
    Solid(Renderer3d),
}

impl World {
    /// A 2-D scene, validated.
    pub fn flat(scene: Scene) -> Result<Self> {
        scene.validate()?;
        Ok(World::Flat(Renderer::new(scene)))
    }

    /// A 3-D scene, validated.
    pub fn solid(scene: Scene3d) -> Result<Self> {
        scene.validate()?;
        Ok(World::Solid(Renderer3d::new(scene)))
    }

    /// Preset `name` of either kind at `width` x `height`, seeded.
    pub fn preset(name: &str, width: u16, height: u16, seed: u64) -> Result<Self> {
        if crate::world3d::presets::PRESETS.contains(&name) {
            Self::solid(crate::world3d::presets::preset(name, width, height, seed)?)
        } else {
            match crate::presets::preset(name, width, height, seed) {
                Err(Error::UnknownPreset { name, .. }) => Err(Error::UnknownPreset {
                    name,
                    known: preset_names().join(", "),
                }),
                other => Self::flat(other?),
            }
        }
    }

    /// A scene TOML of either kind (a 3-D scene is the one with a `trajectory`).
    pub fn from_toml(s: &str) -> Result<Self> {
        let table: toml::Table = toml::from_str(s).map_err(|e| Error::Toml(e.to_string()))?;
        if table.contains_key("trajectory") {
            Self::solid(Scene3d::from_toml(s)?)
        } else {
            Self::flat(Scene::from_toml(s)?)
        }
    }

    pub fn to_toml(&self) -> Result<String> {
        match self {
            World::Flat(r) => r.scene.to_toml(),
            World::Solid(r) => r.scene.to_toml(),
        }
    }

    pub fn resolution(&self) -> Resolution {
        match self {
            World::Flat(r) => r.resolution(),
            World::Solid(r) => r.resolution(),
        }
    }

    /// Renders the intensity image at `t` into `out` (row-major, H x W).
    pub fn render_into(&self, t: f64, out: &mut [f32]) {
        match self {
            World::Flat(r) => r.render_into(t, out),
            World::Solid(r) => r.render_into(t, out),
        }
    }

    /// Renders row by row, handing each finished row to `f` (see
    /// [`Renderer::render_rows`]).
    pub fn render_rows<F>(&self, t: f64, out: &mut [f32], f: F) -> f32
    where
        F: Fn(usize, &mut [f32]) -> f32 + Sync,
    {
        match self {
            World::Flat(r) => r.render_rows(t, out, f),
            World::Solid(r) => r.render_rows(t, out, f),
        }
    }

    /// The intensity image at `t`, shape (H, W).
    pub fn render(&self, t: f64) -> Array2<f32> {
        match self {
            World::Flat(r) => r.render(t),
            World::Solid(r) => r.render(t),
        }
    }

    /// Ground-truth flow from `t0` to `t1`, NaN where invalid.
    pub fn flow(&self, t0: f64, t1: f64) -> FlowField {
        match self {
            World::Flat(r) => r.flow(t0, t1),
            World::Solid(r) => r.flow(t0, t1),
        }
    }

    /// The sharp edge map at `t`: pixels where the noise-free log intensity changes by more
    /// than `threshold` per pixel (central differences).
    pub fn edge_map(&self, t: f64, threshold: f32) -> Array2<bool> {
        crate::render::edges(&self.render(t), threshold)
    }

    /// The camera-frame depth map at `t` (3-D scenes only).
    pub fn depth(&self, t: f64) -> Option<Array2<f32>> {
        match self {
            World::Flat(_) => None,
            World::Solid(r) => Some(r.depth(t)),
        }
    }
}

/// Every preset name, 2-D then 3-D.
pub fn preset_names() -> Vec<&'static str> {
    crate::presets::PRESETS
        .iter()
        .chain(crate::world3d::presets::PRESETS.iter())
        .copied()
        .collect()
}
