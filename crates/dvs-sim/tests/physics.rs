//! The simulator against its own physics: ground-truth flow explains the rendered images,
//! events explain the log-intensity change, thresholds and noise rates do what they say.
#![allow(clippy::unwrap_used)]

mod common;

use dvs_sim::motion::{Motion, Segment};
use dvs_sim::texture::Texture;
use dvs_sim::{Object, Renderer, Scene, SensorConfig, Shape, Simulation};
use ndarray::Array2;

const W: u16 = 96;
const H: u16 = 72;

fn smooth_noise(mean: f64) -> Texture {
    Texture::ValueNoise {
        scale: 32.0,
        octaves: 2,
        mean,
        contrast: 0.9,
    }
}

fn scene(objects: Vec<Object>, camera: Motion) -> Scene {
    Scene {
        width: W,
        height: H,
        seed: 3,
        background: smooth_noise(0.5),
        camera,
        objects,
    }
}

fn seg(velocity: [f64; 2], angular: f64, zoom: f64) -> Segment {
    Segment {
        duration: f64::INFINITY,
        velocity,
        angular,
        zoom,
    }
}

fn object(motion: Motion) -> Object {
    Object {
        shape: Shape::Ellipse { rx: 20.0, ry: 15.0 },
        texture: smooth_noise(0.6),
        motion,
        depth: 0.0,
        visible: None,
    }
}

/// Bilinear sample of `img` at (x, y) in this file's coordinates (pixel centres at
/// half-integers, as the 2-D renderer has them).
fn sample(img: &Array2<f32>, x: f64, y: f64) -> f32 {
    common::bilinear(img, x - 0.5, y - 0.5)
}

/// Warps frame t1 back by the GT flow and compares with frame t0 on valid pixels away
/// from the image border; returns (mean abs error, the same without warping, share of
/// valid pixels).
fn constancy(sc: Scene, t0: f64, t1: f64) -> (f32, f32, f32) {
    let r = Renderer::new(sc);
    let (i0, i1) = (r.render(t0), r.render(t1));
    let f = r.flow(t0, t1);
    let (mut err, mut raw, mut n, mut valid) = (0f32, 0f32, 0usize, 0usize);
    for y in 2..H as usize - 2 {
        for x in 2..W as usize - 2 {
            let (u, v) = (f.u[[y, x]], f.v[[y, x]]);
            if !u.is_finite() {
                continue;
            }
            valid += 1;
            // Score only pixels away from flow discontinuities (object rims mix two
            // surfaces in the anti-aliased render, which no single flow explains).
            let smooth = [(0, 1), (2, 1), (1, 0), (1, 2)].iter().all(|&(dx, dy)| {
                let (nx, ny) = (x + dx - 1, y + dy - 1);
                let (nu, nv) = (f.u[[ny, nx]], f.v[[ny, nx]]);
                nu.is_finite() && (nu - u).abs() < 0.5 && (nv - v).abs() < 0.5
            });
            if !smooth {
                continue;
            }
            let (qx, qy) = (x as f64 + 0.5 + u as f64, y as f64 + 0.5 + v as f64);
            if qx < 1.5 || qy < 1.5 || qx > W as f64 - 1.5 || qy > H as f64 - 1.5 {
                continue;
            }
            err += (sample(&i1, qx, qy) - i0[[y, x]]).abs();
            raw += (i1[[y, x]] - i0[[y, x]]).abs();
            n += 1;
        }
    }
    let k = n.max(1) as f32;
    (
        err / k,
        raw / k,
        valid as f32 / ((W as usize - 4) * (H as usize - 4)) as f32,
    )
}

#[test]
fn brightness_constancy_for_each_motion_type() {
    let centre = [48.0, 36.0];
    let cases: Vec<(&str, Scene)> = vec![
        (
            "object translation",
            scene(
                vec![object(Motion {
                    segments: vec![seg([60.0, -25.0], 0.0, 0.0)],
                    ..Motion::still(centre)
                })],
                Motion::default(),
            ),
        ),
        (
            "object rotation",
            scene(
                vec![object(Motion {
                    segments: vec![seg([0.0, 0.0], 6.0, 0.0)],
                    ..Motion::still(centre)
                })],
                Motion::default(),
            ),
        ),
        (
            "object scale",
            scene(
                vec![object(Motion {
                    segments: vec![seg([0.0, 0.0], 0.0, 4.0)],
                    ..Motion::still(centre)
                })],
                Motion::default(),
            ),
        ),
        (
            "camera translation",
            scene(
                vec![],
                Motion {
                    segments: vec![seg([70.0, 30.0], 0.0, 0.0)],
                    ..Motion::default()
                },
            ),
        ),
        (
            "camera rotation",
            scene(
                vec![],
                Motion {
                    segments: vec![seg([0.0, 0.0], 3.0, 0.0)],
                    ..Motion::default()
                },
            ),
        ),
        (
            "camera zoom",
            scene(
                vec![],
                Motion {
                    segments: vec![seg([0.0, 0.0], 0.0, 3.0)],
                    ..Motion::default()
                },
            ),
        ),
    ];
    for (name, sc) in cases {
        let (err, raw, valid) = constancy(sc, 0.1, 0.13);
        // The warp must explain the change: its error is a small part of the raw change.
        assert!(raw > 0.001, "{name}: the images barely change ({raw})");
        eprintln!("{name}: warp error {err:.5}, raw change {raw:.5}, valid {valid:.2}");
        assert!(
            err < 0.15 * raw && err < 0.005,
            "{name}: warp error {err} vs raw change {raw}"
        );
        assert!(valid > 0.6, "{name}: only {valid} of pixels valid");
    }
}

#[test]
fn flow_is_exact_for_translation_and_marks_occlusion() {
    let sc = Scene {
        objects: vec![
            object(Motion {
                segments: vec![seg([100.0, 0.0], 0.0, 0.0)],
                ..Motion::still([30.0, 36.0])
            }),
            Object {
                depth: -1.0,
                motion: Motion::still([70.0, 36.0]),
                shape: Shape::Rectangle {
                    width: 12.0,
                    height: 60.0,
                },
                ..object(Motion::default())
            },
        ],
        ..scene(vec![], Motion::default())
    };
    let r = Renderer::new(sc);
    // Over 0.2 s the ellipse (x 10..50 at t0) moves 20 px right, to x 30..70.
    let f = r.flow(0.0, 0.2);
    assert!((f.u[[36, 30]] - 20.0).abs() < 1e-4 && f.v[[36, 30]].abs() < 1e-4);
    // Static background and the static bar (x 64..76, in front): zero.
    assert_eq!((f.u[[5, 5]], f.v[[5, 5]]), (0.0, 0.0));
    assert_eq!(f.u[[36, 70]], 0.0);
    assert_eq!(f.u[[36, 5]], 0.0);
    // An ellipse point that moves behind the bar (45 -> 65) is occluded: NaN.
    assert!(f.u[[36, 45]].is_nan(), "{}", f.u[[36, 45]]);
    // Background that the ellipse covers at t1 (x 52) is hidden: NaN.
    assert!(f.u[[36, 52]].is_nan());
}

#[test]
fn events_track_log_intensity_exactly_with_an_ideal_sensor() {
    let sc = scene(
        vec![object(Motion {
            segments: vec![seg([80.0, 20.0], 1.0, 0.0)],
            ..Motion::still([40.0, 36.0])
        })],
        Motion::default(),
    );
    let mut cfg = SensorConfig::ideal();
    cfg.frame_rate_hz = 0.0;
    let dur = 0.2;
    let sim = Simulation::run(sc, &cfg, dur).unwrap();
    let c = cfg.threshold_on as f32;
    let l = |i: f32| (255.0 * i + cfg.log_eps as f32).ln();
    let (a, b) = (sim.renderer.render(0.0), sim.renderer.render(dur));
    let mut net = Array2::<f32>::zeros((H as usize, W as usize));
    for e in sim.events.iter() {
        net[[e.y as usize, e.x as usize]] += e.polarity.sign();
    }
    let mut worst = 0f32;
    for y in 0..H as usize {
        for x in 0..W as usize {
            let resid = (l(b[[y, x]]) - l(a[[y, x]])) - c * net[[y, x]];
            worst = worst.max(resid.abs());
        }
    }
    assert!(
        worst < c + 1e-3,
        "a pixel's events miss its log change by {worst}"
    );
    assert!(sim.events.len() > 1000, "{} events", sim.events.len());
}

#[test]
fn halving_the_threshold_roughly_doubles_the_events() {
    // A high-contrast scene, so each pixel crosses many thresholds (few quantisation effects).
    let mut sc = scene(
        vec![],
        Motion {
            segments: vec![seg([60.0, 20.0], 0.0, 0.0)],
            ..Motion::default()
        },
    );
    sc.background = Texture::Stripes {
        period: 24.0,
        angle: 0.4,
        mean: 0.5,
        contrast: 0.95,
    };
    let mut cfg = SensorConfig::ideal();
    cfg.frame_rate_hz = 0.0;
    let n02 = Simulation::run(sc.clone(), &cfg, 0.2).unwrap().events.len() as f64;
    cfg.threshold_on = 0.1;
    cfg.threshold_off = 0.1;
    let n01 = Simulation::run(sc, &cfg, 0.2).unwrap().events.len() as f64;
    let ratio = n01 / n02;
    assert!((1.7..2.3).contains(&ratio), "ratio {ratio}");
}

#[test]
fn a_still_scene_gives_only_noise_at_the_configured_rates() {
    let sc = scene(vec![object(Motion::still([40.0, 30.0]))], Motion::default());
    let px = (W as f64) * (H as f64);
    let dur = 2.0;
    let mut cfg = SensorConfig::ideal();
    cfg.frame_rate_hz = 0.0;
    assert_eq!(
        Simulation::run(sc.clone(), &cfg, dur).unwrap().events.len(),
        0
    );
    cfg.shot_noise_hz = 1.0;
    let n = Simulation::run(sc.clone(), &cfg, dur).unwrap().events.len() as f64;
    let expect = cfg.shot_noise_hz * px * dur;
    assert!(
        (n - expect).abs() < 5.0 * expect.sqrt(),
        "shot noise {n}, expected {expect}"
    );
    cfg.shot_noise_hz = 0.0;
    cfg.leak_hz = 0.5;
    cfg.random_initial_reference = true;
    let sim = Simulation::run(sc.clone(), &cfg, dur).unwrap();
    let n = sim.events.len() as f64;
    let expect = cfg.leak_hz * px * dur;
    assert!(
        (n - expect).abs() < 0.1 * expect,
        "leak {n}, expected {expect}"
    );
    assert_eq!(
        sim.events.as_slice().count_on(),
        sim.events.len(),
        "leak events are ON"
    );
    cfg.leak_hz = 0.0;
    cfg.hot_pixels = 2;
    cfg.hot_pixel_hz = 300.0;
    let sim = Simulation::run(sc, &cfg, dur).unwrap();
    let mut pixels: Vec<(u16, u16)> = sim.events.iter().map(|e| (e.x, e.y)).collect();
    pixels.sort_unstable();
    pixels.dedup();
    assert!(pixels.len() <= 2);
    let n = sim.events.len() as f64;
    let expect = 300.0 * dur * pixels.len() as f64;
    assert!(
        (n - expect).abs() < 5.0 * expect.sqrt(),
        "hot pixels {n}, expected {expect}"
    );
}

#[test]
fn deterministic_per_seed_and_independent_of_threads() {
    let sc = dvs_sim::presets::preset("shapes", 80, 60, 4).unwrap();
    let cfg = SensorConfig::default();
    let a = Simulation::run(sc.clone(), &cfg, 0.1).unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = one.install(|| Simulation::run(sc.clone(), &cfg, 0.1).unwrap());
    assert_eq!(a.events, b.events);
    assert_eq!(a.frames, b.frames);
    assert_eq!(a.imu, b.imu);
    let mut other = cfg.clone();
    other.seed = 1;
    assert_ne!(Simulation::run(sc, &other, 0.1).unwrap().events, a.events);
}

#[test]
fn scenes_round_trip_through_toml_and_bad_ones_are_rejected() {
    for name in dvs_sim::presets::PRESETS {
        let sc = dvs_sim::presets::preset(name, 128, 128, 7).unwrap();
        let back = Scene::from_toml(&sc.to_toml().unwrap()).unwrap();
        assert_eq!(back, sc, "{name}");
    }
    assert!(
        dvs_sim::presets::preset("nope", 10, 10, 0)
            .unwrap_err()
            .to_string()
            .contains("shapes")
    );
    let mut sc = dvs_sim::presets::preset("shapes", 64, 64, 1).unwrap();
    sc.objects[0].shape = Shape::Ellipse { rx: 0.0, ry: 1.0 };
    assert!(Scene::from_toml(&sc.to_toml().unwrap()).is_err());
    assert!(Scene::from_toml("width = 3").is_err());
    let cfg = SensorConfig {
        threshold_on: -0.1,
        ..SensorConfig::default()
    };
    let sc = dvs_sim::presets::preset("shapes", 32, 32, 1).unwrap();
    assert!(Simulation::run(sc, &cfg, 0.1).is_err());
}

#[test]
fn frames_blur_and_imu_follow_the_camera() {
    let cam = Motion {
        segments: vec![seg([100.0, 0.0], 0.5, 0.0)],
        ..Motion::default()
    };
    let sc = scene(vec![], cam);
    let mut cfg = SensorConfig::ideal();
    cfg.imu_rate_hz = 500.0;
    let sim = Simulation::run(sc.clone(), &cfg, 0.2).unwrap();
    assert_eq!(sim.frames.len(), 6);
    let f = &sim.frames[2];
    let (a, b) = f.exposure.unwrap();
    assert_eq!(b - a, 5000);
    assert_eq!(f.t, (a + b) / 2);
    assert_eq!(sim.imu.len(), 100);
    assert!(sim.imu.iter().all(|s| (s.gyro[2] - 0.5).abs() < 1e-6));
    // Constant velocity: only gravity on the accelerometer, of magnitude g.
    let g = sim.imu[50].accel;
    assert!(
        ((g[0] * g[0] + g[1] * g[1]).sqrt() - 9.81).abs() < 1e-3,
        "{g:?}"
    );
    // Blur: a blurred frame differs from the sharp render at its mid-time more than a sharp one.
    cfg.blur_samples = 8;
    cfg.exposure_us = 20_000.0;
    let blurred = Simulation::run(sc, &cfg, 0.2).unwrap();
    let sharp = sim
        .renderer
        .render(f.t as f64 * 1e-6)
        .mapv(|v| (255.0 * v).round());
    let d = |img: &Array2<u8>| {
        (img.mapv(f32::from) - &sharp)
            .mapv(f32::abs)
            .mean()
            .unwrap()
    };
    let (ds, db) = (d(&f.image), d(&blurred.frames[2].image));
    assert!(ds < 0.6, "sharp frame differs from the render by {ds}");
    assert!(db > 3.0 * ds.max(0.2), "blurred {db} vs sharp {ds}");
}

#[test]
fn edge_map_marks_the_object_outline() {
    let sc = Scene {
        background: Texture::Constant { value: 0.2 },
        objects: vec![Object {
            texture: Texture::Constant { value: 0.8 },
            ..object(Motion::still([48.0, 36.0]))
        }],
        ..scene(vec![], Motion::default())
    };
    let e = Renderer::new(sc).edge_map(0.0, 0.2);
    assert!(e[[36, 48 + 20]] || e[[36, 48 + 19]] || e[[36, 48 + 21]]);
    assert!(!e[[36, 48]] && !e[[5, 5]]);
}
