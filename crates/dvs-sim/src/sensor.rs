//! The DAVIS pixel model: log intensity, contrast-threshold events with interpolated
//! timestamps, threshold mismatch, refractory period, leak, shot noise, hot pixels and an
//! optional bandwidth limit; APS frames with exposure blur and read noise; an IMU.

use crate::error::{Error, Result};
use crate::render::Renderer;
use crate::world::World;
use crate::world3d::Renderer3d;
use dvs_events::{Event, EventBuffer, Frame, ImuSample, Polarity};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Sensor parameters. Defaults follow the thesis's simulator (threshold 0.2) and a DAVIS346.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorConfig {
    /// ON and OFF contrast thresholds in log intensity.
    pub threshold_on: f64,
    pub threshold_off: f64,
    /// Per-pixel threshold mismatch: standard deviation, in log units.
    pub mismatch_sigma: f64,
    /// Events closer than this to the pixel's previous event are dropped (µs).
    pub refractory_us: f64,
    /// Shot noise: random events per pixel per second.
    pub shot_noise_hz: f64,
    /// Leak: the reference drifts so that ON events appear at about this rate per pixel.
    pub leak_hz: f64,
    /// Number of hot pixels and their ON rate.
    pub hot_pixels: usize,
    pub hot_pixel_hz: f64,
    /// First-order low-pass cut-off on log intensity (Hz); `None` is unlimited.
    pub bandwidth_hz: Option<f64>,
    /// Largest log-intensity change any pixel may see in one render sub-step.
    pub max_log_step: f64,
    /// Sub-step bounds (µs).
    pub min_step_us: f64,
    pub max_step_us: f64,
    /// Offset added to intensity (in 8-bit units) before the log: `L = ln(255 I + eps)`.
    pub log_eps: f64,
    /// APS frames per second (0 for none), exposure, blur samples (1 = sharp), read noise (DN).
    pub frame_rate_hz: f64,
    pub exposure_us: f64,
    pub blur_samples: usize,
    pub read_noise_dn: f64,
    /// IMU samples per second (0 for none); the metric scale of the planar camera model.
    pub imu_rate_hz: f64,
    pub focal_px: f64,
    pub depth_m: f64,
    /// Start each pixel's reference at a random level below its log intensity (uniform
    /// within one ON threshold), as real pixels are not in phase; with leak this gives
    /// the configured leak rate from the first second on.
    pub random_initial_reference: bool,
    /// Seeds mismatch and noise (the scene's seed seeds the textures).
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            threshold_on: 0.2,
            threshold_off: 0.2,
            mismatch_sigma: 0.02,
            refractory_us: 100.0,
            shot_noise_hz: 0.1,
            leak_hz: 0.1,
            hot_pixels: 3,
            hot_pixel_hz: 200.0,
            bandwidth_hz: None,
            max_log_step: 0.5,
            min_step_us: 20.0,
            max_step_us: 5000.0,
            log_eps: 1.0,
            frame_rate_hz: 30.0,
            exposure_us: 5000.0,
            blur_samples: 4,
            read_noise_dn: 1.0,
            imu_rate_hz: 1000.0,
            focal_px: 226.0,
            depth_m: 3.0,
            random_initial_reference: true,
            seed: 0,
        }
    }
}

impl SensorConfig {
    /// No mismatch, noise, refractory period, blur or read noise: events follow intensity exactly.
    pub fn ideal() -> Self {
        SensorConfig {
            mismatch_sigma: 0.0,
            refractory_us: 0.0,
            shot_noise_hz: 0.0,
            leak_hz: 0.0,
            hot_pixels: 0,
            blur_samples: 1,
            read_noise_dn: 0.0,
            random_initial_reference: false,
            ..SensorConfig::default()
        }
    }

    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64, what: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Config(format!("{what} must be > 0, got {v}")))
            }
        };
        let nonneg = |v: f64, what: &str| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::Config(format!("{what} must be >= 0, got {v}")))
            }
        };
        pos(self.threshold_on, "threshold_on")?;
        pos(self.threshold_off, "threshold_off")?;
        pos(self.max_log_step, "max_log_step")?;
        pos(self.min_step_us, "min_step_us")?;
        pos(self.log_eps, "log_eps")?;
        pos(self.focal_px, "focal_px")?;
        pos(self.depth_m, "depth_m")?;
        if self.max_step_us < self.min_step_us {
            return Err(Error::Config("max_step_us is below min_step_us".into()));
        }
        for (v, w) in [
            (self.mismatch_sigma, "mismatch_sigma"),
            (self.refractory_us, "refractory_us"),
            (self.shot_noise_hz, "shot_noise_hz"),
            (self.leak_hz, "leak_hz"),
            (self.hot_pixel_hz, "hot_pixel_hz"),
            (self.frame_rate_hz, "frame_rate_hz"),
            (self.exposure_us, "exposure_us"),
            (self.read_noise_dn, "read_noise_dn"),
            (self.imu_rate_hz, "imu_rate_hz"),
        ] {
            nonneg(v, w)?;
        }
        if let Some(b) = self.bandwidth_hz {
            pos(b, "bandwidth_hz")?;
        }
        Ok(())
    }
}

/// What a simulation produces.
#[derive(Debug, Clone)]
pub struct Output {
    pub events: EventBuffer,
    pub frames: Vec<Frame>,
    pub imu: Vec<ImuSample>,
    /// Render sub-steps taken.
    pub steps: usize,
}

#[inline]
fn log_i(i: f32, eps: f64) -> f32 {
    (255.0 * i + eps as f32).ln()
}

/// Runs the pixel model over `[0, duration)` seconds. Deterministic for a given scene and
/// `cfg.seed`, whatever the number of threads.
pub fn simulate(
    r: &World,
    cfg: &SensorConfig,
    duration: f64,
    mut progress: impl FnMut(f64),
) -> Result<Output> {
    cfg.validate()?;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(Error::Config(format!(
            "duration must be > 0 s, got {duration}"
        )));
    }
    let res = r.resolution();
    let (w, h) = (res.width as usize, res.height as usize);
    let n = w * h;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let pixels = Pixels::draw(cfg, n, &mut rng)?;

    let mut prev = vec![0f32; n];
    r.render_into(0.0, &mut prev);
    prev.iter_mut().for_each(|v| *v = log_i(*v, cfg.log_eps));
    let mut reference = prev.clone();
    if cfg.random_initial_reference {
        for (r, c) in reference.iter_mut().zip(&pixels.c_on) {
            *r -= rng.random::<f32>() * c;
        }
    }
    let mut last_t = vec![f64::NEG_INFINITY; n];
    let mut cur = vec![0f32; n];
    let tau = cfg
        .bandwidth_hz
        .map(|f| 1.0 / (2.0 * std::f64::consts::PI * f));

    let mut events = EventBuffer::new();
    let mut t = 0.0f64;
    let mut dt = cfg.max_step_us * 1e-6;
    let (dt_min, dt_max) = (cfg.min_step_us * 1e-6, cfg.max_step_us * 1e-6);
    let refr = cfg.refractory_us * 1e-6;
    let mut steps = 0usize;
    while t < duration {
        let step = dt.min(duration - t);
        let a = tau.map_or(1.0, |tau| (1.0 - (-step / tau).exp()) as f32);
        // Render, take the log (through the optional low-pass) and the largest change of
        // any pixel in one row-parallel pass; the change decides whether the step was small
        // enough.
        let eps = cfg.log_eps;
        let prev_ref = &prev;
        let max_d = r.render_rows(t + step, &mut cur, |y, row| {
            let p = &prev_ref[y * w..(y + 1) * w];
            let mut m = 0f32;
            for (c, &pk) in row.iter_mut().zip(p) {
                *c = pk + a * (log_i(*c, eps) - pk);
                let d = (*c - pk).abs();
                if d > m {
                    m = d;
                }
            }
            m
        }) as f64;
        if max_d > 2.0 * cfg.max_log_step && step > dt_min * 1.0001 {
            dt = (step * 0.5).max(dt_min);
            continue;
        }
        steps += 1;
        let mut step_ev = crossings(
            (&prev, &cur),
            (&mut reference, &mut last_t),
            &pixels,
            w,
            (t, step, refr),
        );
        step_ev.extend(pixels.noise(cfg, w, (t, step), &mut rng));
        step_ev.sort_unstable_by_key(|e| (e.0, e.2, e.1, e.3));
        for (tu, x, y, on) in step_ev {
            events.push(Event {
                t: tu,
                x,
                y,
                polarity: Polarity::from_bool(on),
            });
        }
        std::mem::swap(&mut prev, &mut cur);
        t += step;
        dt = (step * (cfg.max_log_step / max_d.max(1e-9))).clamp(dt_min, dt_max);
        progress(t / duration);
    }
    let frames = aps_frames(r, cfg, duration, &mut rng);
    let imu = imu_samples(r, cfg, duration);
    Ok(Output {
        events,
        frames,
        imu,
        steps,
    })
}

/// Each pixel's fixed traits, drawn once per simulation: its ON and OFF thresholds (the
/// nominal ones with Gaussian mismatch, at least a quarter of them), its leak rate, and
/// the hot pixels.
struct Pixels {
    c_on: Vec<f32>,
    c_off: Vec<f32>,
    leak: Vec<f32>,
    hot: Vec<usize>,
}

impl Pixels {
    fn draw(cfg: &SensorConfig, n: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        let normal = Normal::new(0.0, cfg.mismatch_sigma.max(1e-12))
            .map_err(|e| Error::Config(e.to_string()))?;
        let mut thr = |c: f64| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    let d = if cfg.mismatch_sigma > 0.0 {
                        normal.sample(rng)
                    } else {
                        0.0
                    };
                    (c + d).max(0.25 * c) as f32
                })
                .collect()
        };
        let c_on = thr(cfg.threshold_on);
        let c_off = thr(cfg.threshold_off);
        let leak: Vec<f32> = (0..n)
            .map(|_| (cfg.leak_hz * (0.5 + rng.random::<f64>())) as f32)
            .collect();
        let hot: Vec<usize> = (0..cfg.hot_pixels.min(n))
            .map(|_| rng.random_range(0..n))
            .collect();
        Ok(Pixels {
            c_on,
            c_off,
            leak,
            hot,
        })
    }

    /// The noise events of the step `(t, step)`: shot noise anywhere, hot pixels at their
    /// rate (both Poisson in the step).
    fn noise(
        &self,
        cfg: &SensorConfig,
        w: usize,
        (t, step): (f64, f64),
        rng: &mut ChaCha8Rng,
    ) -> Vec<(i64, u16, u16, bool)> {
        let n = self.c_on.len();
        let poisson = |lambda: f64, rng: &mut ChaCha8Rng| -> u64 {
            if lambda <= 0.0 {
                0
            } else {
                Poisson::new(lambda).map_or(0, |p| p.sample(rng) as u64)
            }
        };
        let n_shot = poisson(cfg.shot_noise_hz * n as f64 * step, rng);
        let hot_counts: Vec<u64> = self
            .hot
            .iter()
            .map(|_| poisson(cfg.hot_pixel_hz * step, rng))
            .collect();
        let mut out = Vec::new();
        for _ in 0..n_shot {
            let k = rng.random_range(0..n);
            let te = t + step * rng.random::<f64>();
            out.push((
                (te * 1e6).round() as i64,
                (k % w) as u16,
                (k / w) as u16,
                rng.random::<bool>(),
            ));
        }
        for (&k, &c) in self.hot.iter().zip(&hot_counts) {
            for _ in 0..c {
                let te = t + step * rng.random::<f64>();
                out.push((
                    (te * 1e6).round() as i64,
                    (k % w) as u16,
                    (k / w) as u16,
                    true,
                ));
            }
        }
        out
    }
}

/// The threshold crossings of one step from the log images `prev` to `cur`, row by row in
/// parallel, timestamps interpolated linearly; updates each pixel's reference level and
/// last event time (the refractory period `refr`).
fn crossings(
    (prev, cur): (&[f32], &[f32]),
    (reference, last_t): (&mut [f32], &mut [f64]),
    px: &Pixels,
    w: usize,
    (t, step, refr): (f64, f64, f64),
) -> Vec<(i64, u16, u16, bool)> {
    let rows: Vec<Vec<(f64, u16, u16, bool)>> = reference
        .par_chunks_mut(w)
        .zip(last_t.par_chunks_mut(w))
        .enumerate()
        .map(|(y, (refs, lasts))| {
            let mut out = Vec::new();
            for x in 0..w {
                let k = y * w + x;
                let (l0, l1) = (prev[k], cur[k]);
                refs[x] -= px.leak[k] * px.c_on[k] * step as f32;
                let span = l1 - l0;
                loop {
                    let d = l1 - refs[x];
                    let (on, c) = if d >= px.c_on[k] {
                        (true, px.c_on[k])
                    } else if -d >= px.c_off[k] {
                        (false, px.c_off[k])
                    } else {
                        break;
                    };
                    refs[x] += if on { c } else { -c };
                    let frac = if span.abs() > 1e-9 {
                        ((refs[x] - l0) / span).clamp(0.0, 1.0)
                    } else {
                        1.0
                    };
                    let te = t + step * frac as f64;
                    if te - lasts[x] >= refr {
                        out.push((te, x as u16, y as u16, on));
                        lasts[x] = te;
                    }
                }
            }
            out
        })
        .collect();
    rows.into_iter()
        .flatten()
        .map(|(te, x, y, on)| ((te * 1e6).round() as i64, x, y, on))
        .collect()
}

/// APS frames: each the mean of `blur_samples` renders over its exposure, plus read noise;
/// stamped at mid-exposure.
fn aps_frames(r: &World, cfg: &SensorConfig, duration: f64, rng: &mut ChaCha8Rng) -> Vec<Frame> {
    if cfg.frame_rate_hz <= 0.0 {
        return Vec::new();
    }
    let res = r.resolution();
    let (w, h) = (res.width as usize, res.height as usize);
    let exp = cfg.exposure_us * 1e-6;
    let k = cfg.blur_samples.max(1);
    let noise = Normal::new(0.0, cfg.read_noise_dn.max(1e-12)).ok();
    let mut out = Vec::new();
    let mut i = 0u32;
    loop {
        let mid = exp / 2.0 + f64::from(i) / cfg.frame_rate_hz;
        if mid >= duration {
            break;
        }
        let mut acc = vec![0f32; w * h];
        let mut buf = vec![0f32; w * h];
        for s in 0..k {
            let ts = if k == 1 {
                mid
            } else {
                mid - exp / 2.0 + exp * s as f64 / (k - 1) as f64
            };
            r.render_into(ts, &mut buf);
            acc.iter_mut()
                .zip(&buf)
                .for_each(|(a, b)| *a += b / k as f32);
        }
        let px: Vec<u8> = acc
            .iter()
            .map(|&v| {
                let nz = match (&noise, cfg.read_noise_dn > 0.0) {
                    (Some(d), true) => d.sample(rng),
                    _ => 0.0,
                };
                (255.0 * v as f64 + nz).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        let to_us = |t: f64| (t * 1e6).round() as i64;
        out.push(Frame {
            t: to_us(mid),
            exposure: Some((to_us(mid - exp / 2.0), to_us(mid + exp / 2.0))),
            image: Array2::from_shape_vec((h, w), px).unwrap_or_else(|_| Array2::zeros((h, w))),
        });
        i += 1;
    }
    out
}

/// IMU samples at `cfg.imu_rate_hz` over `[0, duration)`: from the planar camera model in
/// a 2-D scene, from the camera's 6-DoF motion in a 3-D one.
fn imu_samples(r: &World, cfg: &SensorConfig, duration: f64) -> Vec<ImuSample> {
    if cfg.imu_rate_hz <= 0.0 {
        return Vec::new();
    }
    match r {
        World::Flat(f) => imu_planar(f, cfg, duration),
        World::Solid(s) => imu_6dof(s, cfg, duration),
    }
}

/// The IMU of a camera on a 6-DoF trajectory, in the camera frame (x right, y down, z
/// forward): the gyro reads the body angular velocity, the accelerometer the world
/// acceleration (central differences of the world velocity over one IMU period) minus
/// gravity (9.81 m/s² down world z), rotated into the camera frame. A camera at rest,
/// level, reads (0, -9.81, 0), as the planar model does.
fn imu_6dof(r: &Renderer3d, cfg: &SensorConfig, duration: f64) -> Vec<ImuSample> {
    let hstep = 0.5 / cfg.imu_rate_hz;
    (0..)
        .map(|i| f64::from(i) / cfg.imu_rate_hz)
        .take_while(|&t| t < duration)
        .map(|t| {
            let t0 = (t - hstep).max(0.0);
            let (a, b) = (r.camera_velocity(t0).1, r.camera_velocity(t + hstep).1);
            let dt = t + hstep - t0;
            let specific = [0, 1, 2].map(|j| (b[j] - a[j]) / dt + if j == 2 { 9.81 } else { 0.0 });
            let acc = r.camera_pose(t).r.apply_t(specific);
            let gyro = r.camera_velocity(t).0;
            ImuSample {
                t: (t * 1e6).round() as i64,
                accel: acc.map(|v| v as f32),
                gyro: gyro.map(|v| v as f32),
            }
        })
        .collect()
}

/// IMU of the planar camera model: a camera at `depth_m` from a fronto-parallel scene with
/// focal length `focal_px`. Image translation `v` px/s is a camera velocity `-v Z / f` m/s,
/// zoom rate `z` is a forward velocity `z Z`, rotation about the optical axis is gyro z.
/// The accelerometer reads the derivative of that velocity (central differences over one
/// IMU period) minus gravity, gravity pointing along +y of the unrotated camera. Units are
/// m/s² and rad/s, as in MVSEC.
fn imu_planar(r: &Renderer, cfg: &SensorConfig, duration: f64) -> Vec<ImuSample> {
    let cam = &r.scene.camera;
    let k = cfg.depth_m / cfg.focal_px;
    let vel = |t: f64| {
        let s = cam.velocity(t);
        [-s.velocity[0] * k, -s.velocity[1] * k, s.zoom * cfg.depth_m]
    };
    let hstep = 0.5 / cfg.imu_rate_hz;
    (0..)
        .map(|i| f64::from(i) / cfg.imu_rate_hz)
        .take_while(|&t| t < duration)
        .map(|t| {
            let (a, b) = (vel((t - hstep).max(0.0)), vel(t + hstep));
            let dt = t + hstep - (t - hstep).max(0.0);
            let theta = cam.pose(t).theta;
            let (s, c) = theta.sin_cos();
            // Gravity (0, 9.81, 0) seen from a camera rolled by theta.
            let g = [9.81 * s, 9.81 * c, 0.0];
            let acc = [0, 1, 2].map(|j| ((b[j] - a[j]) / dt - g[j]) as f32);
            ImuSample {
                t: (t * 1e6).round() as i64,
                accel: acc,
                gyro: [0.0, 0.0, cam.velocity(t).angular as f32],
            }
        })
        .collect()
}
