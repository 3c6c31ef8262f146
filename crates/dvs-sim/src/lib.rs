//! # dvs-sim
//!
//! An event-camera simulator with exact ground-truth optical flow, so that every later
//! crate has data with known answers and the README's default runs with no downloads.
//!
//! - [`Scene`]: TOML data — a textured background seen by a moving camera (a similarity
//!   about the optical axis), textured shapes with piecewise-constant-velocity motion
//!   (translation, rotation, scale), depth order and appearance windows; [`presets`].
//! - [`Renderer`]: anti-aliased intensity at any time, ground-truth flow between any two
//!   times with NaN where the point leaves the view or is occluded, the sharp edge map.
//! - [`world3d`]: a pinhole camera on a 6-DoF trajectory among textured planes and boxes
//!   at real depths ([`Scene3d`], [`Renderer3d`]): parallax, a ground plane in
//!   perspective, a focus of expansion, with ground truth from depth and relative motion.
//! - [`World`]: either kind of scene behind one interface.
//! - [`sensor::simulate`]: the DAVIS pixel model. Each pixel keeps a reference log
//!   intensity `L = ln(255 I + eps)`; an ON (OFF) event fires each time `L` rises (falls)
//!   a threshold `C_on` (`C_off`, default 0.2, per-pixel mismatch) from the reference,
//!   stamped by linear interpolation inside adaptive render sub-steps; refractory period,
//!   leak, shot noise, hot pixels, optional low-pass bandwidth; APS frames with exposure
//!   blur and read noise; an IMU consistent with the camera motion.
//!
//! ```
//! let scene = dvs_sim::presets::preset("shapes", 64, 48, 1).unwrap();
//! let sim = dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), 0.05).unwrap();
//! assert!(sim.events.len() > 0);
//! ```

mod error;
pub mod motion;
pub mod output;
pub mod presets;
mod render;
pub mod scene;
pub mod sensor;
pub mod texture;
mod world;
pub mod world3d;

pub use error::{Error, Result};
pub use render::Renderer;
pub use scene::{Object, Scene, Shape};
pub use sensor::SensorConfig;
pub use world::{World, preset_names};
pub use world3d::{Renderer3d, Scene3d};

use dvs_events::{EventBuffer, FlowField, Frame, ImuSample, Resolution};

/// A finished simulation: the recording and the means to ask for ground truth.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The scene, to render or ask for ground truth at any time.
    pub renderer: World,
    pub config: SensorConfig,
    pub duration: f64,
    pub events: EventBuffer,
    pub frames: Vec<Frame>,
    pub imu: Vec<ImuSample>,
    /// Render sub-steps the pixel model took.
    pub steps: usize,
}

impl Simulation {
    /// Simulates `duration` seconds of the 2-D `scene`.
    pub fn run(scene: Scene, cfg: &SensorConfig, duration: f64) -> Result<Self> {
        Self::run_with_progress(scene, cfg, duration, |_| {})
    }

    /// As [`Simulation::run`], calling `progress` with the completed fraction.
    pub fn run_with_progress(
        scene: Scene,
        cfg: &SensorConfig,
        duration: f64,
        progress: impl FnMut(f64),
    ) -> Result<Self> {
        Self::run_world(World::flat(scene)?, cfg, duration, progress)
    }

    /// Simulates `duration` seconds of a scene of either kind, calling `progress` with the
    /// completed fraction.
    pub fn run_world(
        renderer: World,
        cfg: &SensorConfig,
        duration: f64,
        progress: impl FnMut(f64),
    ) -> Result<Self> {
        let out = sensor::simulate(&renderer, cfg, duration, progress)?;
        Ok(Simulation {
            renderer,
            config: cfg.clone(),
            duration,
            events: out.events,
            frames: out.frames,
            imu: out.imu,
            steps: out.steps,
        })
    }

    /// Simulates `secs` seconds of the preset `name` at `width` x `height`, the scene and
    /// the default sensor both seeded with `seed` (how the datasets.toml suites are made).
    pub fn preset(
        name: &str,
        width: u16,
        height: u16,
        seed: u64,
        secs: f64,
        progress: impl FnMut(f64),
    ) -> Result<Self> {
        let world = World::preset(name, width, height, seed)?;
        let cfg = SensorConfig {
            seed,
            ..SensorConfig::default()
        };
        Self::run_world(world, &cfg, secs, progress)
    }

    pub fn resolution(&self) -> Resolution {
        self.renderer.resolution()
    }

    /// The simulation as an in-memory recording labelled `name`, with the ground truth
    /// between consecutive frames (what writing and re-reading it would give).
    pub fn to_recording(&self, name: &str) -> dvs_events::Recording {
        dvs_events::Recording {
            path: name.into(),
            format: dvs_events::Format::Rpg,
            resolution: self.resolution(),
            events: self.events.clone(),
            frames: self.frames.clone(),
            imu: self.imu.clone(),
            flow: self.frame_flows(1),
        }
    }

    /// Ground-truth flow between the APS frames `i` and `i + gap` for every `i` (MVSEC's
    /// dt = 1 is `gap = 1`, dt = 4 is `gap = 4`), timestamped like MVSEC's `flow_dist`.
    pub fn frame_flows(&self, gap: usize) -> Vec<FlowField> {
        let gap = gap.max(1);
        self.frames
            .windows(gap + 1)
            .map(|w| {
                self.renderer
                    .flow(w[0].t as f64 * 1e-6, w[gap].t as f64 * 1e-6)
            })
            .collect()
    }
}
