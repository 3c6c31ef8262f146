//! The 3-D simulator against geometry: the ground-truth flow is the rotational field
//! under pure rotation, the expansion under forward motion, a plane's homography in
//! general, NaN where a point is hidden; warping by it explains the rendered images of
//! every preset; the IMU reads the motion; output is the same whatever the thread count.
#![allow(clippy::unwrap_used)]

mod common;

use common::bilinear as sample;
use dvs_sim::texture::Texture;
use dvs_sim::world3d::geometry::{Pose3, V3, add, dot, scale};
use dvs_sim::world3d::{Attitude, Body, Intrinsics, Scene3d, Solid, Trajectory, Twist, presets};
use dvs_sim::{Renderer3d, SensorConfig, Simulation, World};
use std::f64::consts::PI;

const W: u16 = 96;
const H: u16 = 72;

fn texture() -> Texture {
    Texture::ValueNoise {
        scale: 40.0,
        octaves: 4,
        mean: 0.5,
        contrast: 0.8,
    }
}

/// A rectangle at `centre` facing back along `yaw` (towards a camera looking along yaw).
fn wall(size: [f64; 2], centre: V3, yaw: f64) -> Body {
    Body {
        solid: Solid::Quad { size },
        texture: texture(),
        texel_m: 0.01,
        motion: Trajectory::still(
            centre,
            Attitude {
                yaw: yaw + PI,
                ..Attitude::default()
            },
        ),
        attached: false,
    }
}

fn scene(camera: Trajectory, bodies: Vec<Body>) -> Scene3d {
    Scene3d {
        camera: Intrinsics::davis346(W, H),
        seed: 4,
        sky: 0.3,
        trajectory: camera,
        bodies,
    }
}

fn forever(velocity: V3, angular: V3) -> Vec<Twist> {
    vec![Twist {
        duration: f64::INFINITY,
        velocity,
        angular,
    }]
}

/// Checks every valid pixel's flow against `want(x, y)`; returns the share of valid pixels.
fn check(r: &Renderer3d, t0: f64, t1: f64, tol: f64, want: impl Fn(f64, f64) -> [f64; 2]) -> f64 {
    let f = r.flow(t0, t1);
    let mut valid = 0;
    for ((y, x), &u) in f.u.indexed_iter() {
        if u.is_nan() {
            continue;
        }
        valid += 1;
        let e = want(x as f64, y as f64);
        let v = f.v[[y, x]];
        assert!(
            (f64::from(u) - e[0]).abs() < tol && (f64::from(v) - e[1]).abs() < tol,
            "pixel ({x}, {y}): flow ({u}, {v}), expected {e:?}"
        );
    }
    valid as f64 / f.u.len() as f64
}

fn project_rotation(r: &Renderer3d, t0: f64, t1: f64, x: f64, y: f64) -> [f64; 2] {
    let k = r.intrinsics();
    let (c0, c1) = (r.camera_pose(t0), r.camera_pose(t1));
    let p = k.project(c1.r.apply_t(c0.r.apply(k.ray(x, y))));
    [p[0] - x, p[1] - y]
}

#[test]
fn under_pure_rotation_the_flow_is_the_rotational_field_at_every_depth() {
    let sc = presets::preset("rotation", W, H, 2).unwrap();
    let r = Renderer3d::new(sc);
    let d = r.depth(1.2);
    let finite: Vec<f32> = d.iter().copied().filter(|v| v.is_finite()).collect();
    let (lo, hi) = finite
        .iter()
        .fold((f32::INFINITY, 0f32), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(hi > 1.5 * lo, "the room spans depths {lo}..{hi} m");
    let valid = check(&r, 1.2, 1.23, 1e-3, |x, y| {
        project_rotation(&r, 1.2, 1.23, x, y)
    });
    assert!(valid > 0.8, "{valid}");
}

#[test]
fn moving_towards_a_fronto_parallel_plane_gives_the_expansion() {
    // Camera at the origin looking along +x at a wall 4 m away, driving at 2 m/s.
    let cam = Trajectory {
        segments: forever([0.0, 0.0, 2.0], [0.0; 3]),
        ..Trajectory::still([0.0; 3], Attitude::default())
    };
    let r = Renderer3d::new(scene(cam, vec![wall([40.0, 40.0], [4.0, 0.0, 0.0], 0.0)]));
    let k = *r.intrinsics();
    let (z, dt) = (4.0, 0.05);
    let (c, vdt) = ([k.cx, k.cy], 2.0 * dt);
    // Exactly (x - c) v dt / (Z - v dt); to first order in dt, (x - c) v dt / Z.
    let valid = check(&r, 0.0, dt, 1e-4, |x, y| {
        let g = vdt / (z - vdt);
        [(x - c[0]) * g, (y - c[1]) * g]
    });
    assert!(valid > 0.9, "{valid}");
    let f = r.flow(0.0, 1e-3);
    let first = (0.0 - c[0]) * 2.0 * 1e-3 / z;
    assert!((f64::from(f.u[[0, 0]]) - first).abs() < 1e-3 * first.abs());
}

#[test]
fn a_planes_flow_is_its_homography_under_any_camera_motion() {
    let plane = Body {
        motion: Trajectory::still(
            [5.0, 0.5, -0.3],
            Attitude {
                yaw: PI + 0.4,
                pitch: -0.3,
                roll: 0.2,
            },
        ),
        ..wall([30.0, 30.0], [0.0; 3], 0.0)
    };
    let normal_w = plane.motion.start().r.column(2);
    let point_w = plane.motion.start().t;
    let cam = Trajectory {
        segments: forever([0.4, -0.3, 1.5], [0.2, -0.5, 0.3]),
        ..Trajectory::still(
            [0.0, 0.0, 0.0],
            Attitude {
                yaw: 0.1,
                pitch: 0.05,
                roll: 0.0,
            },
        )
    };
    let r = Renderer3d::new(scene(cam, vec![plane]));
    let k = *r.intrinsics();
    let (t0, t1) = (0.3, 0.36);
    let (c0, c1) = (r.camera_pose(t0), r.camera_pose(t1));
    // X1 = R X0 + t; the plane n · X0 = d in camera 0: X1 ∝ (R + t nᵀ / d) r.
    let rel: Pose3 = c1.inverse().compose(&c0);
    let n = c0.r.apply_t(normal_w);
    let d = dot(n, c0.invert(point_w));
    let valid = check(&r, t0, t1, 1e-4, |x, y| {
        let ray = k.ray(x, y);
        let q = add(rel.r.apply(ray), scale(rel.t, dot(n, ray) / d));
        let p = k.project(q);
        [p[0] - x, p[1] - y]
    });
    assert!(valid > 0.5, "{valid}");
}

#[test]
fn points_hidden_at_t1_are_nan_and_a_moving_body_moves_exactly() {
    // A wall 5 m away; a board 2 m away moving right in the image at 1 m/s.
    let mut board = wall([0.6, 0.6], [2.0, 0.0, 0.0], 0.0);
    board.texture = Texture::Checker {
        size: 6.0,
        mean: 0.5,
        contrast: 0.9,
    };
    // The board faces the camera (yaw pi): its local x is world +y, image left, so -x in
    // its own frame moves it right in the image.
    board.motion.segments = forever([-1.0, 0.0, 0.0], [0.0; 3]);
    let cam = Trajectory::still([0.0; 3], Attitude::default());
    let r = Renderer3d::new(scene(
        cam,
        vec![wall([20.0, 20.0], [5.0, 0.0, 0.0], 0.0), board],
    ));
    let k = *r.intrinsics();
    let dt = 0.1;
    let shift = k.fx * dt / 2.0;
    let f = r.flow(0.0, dt);
    let d = r.depth(0.0);
    let y = k.cy.round() as usize;
    // The board's right edge at t0 on the centre row.
    let right = (0..usize::from(W))
        .rev()
        .find(|&x| d[[y, x]] < 3.0)
        .unwrap();
    for x in right + 2..right + shift as usize - 1 {
        assert!(
            f.u[[y, x]].is_nan(),
            "wall pixel {x} is covered at t1 but valid"
        );
    }
    let beyond = right + shift as usize + 3;
    assert!(
        f.u[[y, beyond]].abs() < 1e-6,
        "static wall moves: {}",
        f.u[[y, beyond]]
    );
    for x in 0..=right {
        if d[[y, x]] < 3.0 {
            assert!(
                (f64::from(f.u[[y, x]]) - shift).abs() < 1e-4,
                "board pixel {x}"
            );
        }
    }
}

/// Warps the render at `t1` back by the GT flow onto the render at `t0`, at pixels away
/// from flow discontinuities (where a pixel mixes two surfaces) whose intensity changes
/// by more than 0.005: (mean warp error, mean change without warping, pixels). Where the
/// image does not change (uniform areas, a lane line sliding along itself) a bilinear
/// warp has nothing to explain and only blurs sub-pixel lines.
fn warp_error(r: &Renderer3d, t0: f64, t1: f64, negate: bool) -> (f32, f32, usize) {
    let (i0, i1, f) = (r.render(t0), r.render(t1), r.flow(t0, t1));
    let (h, w) = i0.dim();
    let k = if negate { -1.0 } else { 1.0 };
    let (mut err, mut raw, mut n) = (0f32, 0f32, 0usize);
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let (u, v) = (f.u[[y, x]], f.v[[y, x]]);
            let smooth = [(1, 0), (0, 1), (2, 1), (1, 2)].iter().all(|&(dx, dy)| {
                let (nu, nv) = (f.u[[y + dy - 1, x + dx - 1]], f.v[[y + dy - 1, x + dx - 1]]);
                nu.is_finite() && (nu - u).abs() < 0.3 && (nv - v).abs() < 0.3
            });
            let change = (i1[[y, x]] - i0[[y, x]]).abs();
            if !u.is_finite() || !smooth || change < 0.005 {
                continue;
            }
            let (qx, qy) = (x as f64 + k * f64::from(u), y as f64 + k * f64::from(v));
            err += (sample(&i1, qx, qy) - i0[[y, x]]).abs();
            raw += change;
            n += 1;
        }
    }
    (err / n.max(1) as f32, raw / n.max(1) as f32, n)
}

#[test]
fn warping_by_the_ground_truth_explains_every_3d_preset() {
    // At twice the other tests' resolution, so that the street's lane lines (0.15 m wide)
    // are wider than a pixel where the test looks.
    for name in presets::PRESETS {
        let r = Renderer3d::new(presets::preset(name, 2 * W, 2 * H, 3).unwrap());
        let (err, raw, n) = warp_error(&r, 0.5, 0.52, false);
        eprintln!("{name}: warp error {err:.5}, raw change {raw:.5}, {n} pixels");
        assert!(n > 300, "{name}: {n} pixels scored");
        assert!(
            err < 0.3 * raw,
            "{name}: warp error {err} vs raw change {raw}"
        );
        // The flow turned round explains nothing.
        let (wrong, _, _) = warp_error(&r, 0.5, 0.52, true);
        assert!(
            wrong > raw,
            "{name}: the reversed flow's error {wrong} vs {raw}"
        );
    }
}

#[test]
fn the_imu_reads_the_six_dof_motion() {
    let cfg = SensorConfig {
        imu_rate_hz: 200.0,
        frame_rate_hz: 0.0,
        ..SensorConfig::ideal()
    };
    // Level and still: gravity alone, up in world = -y in the camera.
    let still = scene(Trajectory::still([0.0; 3], Attitude::default()), vec![]);
    let sim = Simulation::run_world(World::solid(still).unwrap(), &cfg, 0.05, |_| {}).unwrap();
    let s = sim.imu[3];
    assert!(s.accel[0].abs() < 1e-5 && (s.accel[1] + 9.81).abs() < 1e-5 && s.accel[2].abs() < 1e-5);
    assert!(s.gyro.iter().all(|g| g.abs() < 1e-9));
    // Driving a circle: yaw rate v / r, centripetal v² / r towards the centre (camera +x
    // for a right turn).
    let (v, rad) = (10.0, 20.0);
    let turn = Trajectory {
        segments: forever([0.0, 0.0, v], [0.0, v / rad, 0.0]),
        ..Trajectory::still([0.0; 3], Attitude::default())
    };
    let sim = Simulation::run_world(
        World::solid(scene(turn, vec![])).unwrap(),
        &cfg,
        0.1,
        |_| {},
    )
    .unwrap();
    let s = sim.imu[10];
    assert!((f64::from(s.gyro[1]) - v / rad).abs() < 1e-6);
    assert!(
        (f64::from(s.accel[0]) - v * v / rad).abs() < 1e-2,
        "{:?}",
        s.accel
    );
    assert!((s.accel[1] + 9.81).abs() < 1e-3 && s.accel[2].abs() < 1e-2);
}

#[test]
fn scenes_round_trip_and_simulate_the_same_on_any_thread_count() {
    let sc = presets::preset("street-driving", 48, 36, 5).unwrap();
    let text = sc.to_toml().unwrap();
    assert_eq!(Scene3d::from_toml(&text).unwrap(), sc);
    assert!(matches!(World::from_toml(&text).unwrap(), World::Solid(_)));
    assert_ne!(presets::preset("street-driving", 48, 36, 6).unwrap(), sc);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| Simulation::preset("room-flying", 48, 36, 7, 0.15, |_| {}).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert!(a.events.len() > 100);
    assert_eq!(a.events, b.events);
    assert_eq!(a.frames, b.frames);
}

#[test]
fn the_driving_preset_keeps_making_events() {
    let sim = Simulation::preset("street-driving", W, H, 11, 3.0, |_| {}).unwrap();
    let ts = sim.events.as_slice().t;
    let counts: Vec<usize> = sim
        .frames
        .windows(2)
        .map(|w| ts.partition_point(|&t| t < w[1].t) - ts.partition_point(|&t| t < w[0].t))
        .collect();
    let mut sorted = counts.clone();
    sorted.sort_unstable();
    let median = sorted[sorted.len() / 2];
    eprintln!("events per frame pair: median {median}, min {}", sorted[0]);
    assert!(median > 100);
    assert!(sorted[0] * 4 >= median, "{counts:?}");
}

#[test]
fn a_written_3d_simulation_carries_its_depth_edges_and_scene() {
    let sim = Simulation::preset("speed-change-3d", 32, 24, 1, 0.2, |_| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    dvs_sim::output::write(
        &sim,
        &out,
        dvs_sim::output::OutFormat::Npz,
        dvs_events::Overwrite::Refuse,
    )
    .unwrap();
    let truth = dvs_sim::output::read_frame_truth(&out.join("frame_truth.npz")).unwrap();
    let (t, edges) = (truth.t, truth.edges);
    let depth = truth.depth.unwrap();
    assert_eq!(t.len(), sim.frames.len());
    assert_eq!(depth.dim(), (sim.frames.len(), 24, 32));
    assert_eq!(edges.dim(), depth.dim());
    // The wall is 6 m away, the boxes nearer; edges outline them.
    assert!(depth.iter().all(|&d| d > 0.5 && d <= 6.0 + 1e-3));
    assert!(depth.iter().any(|&d| d < 4.0));
    assert!(edges.iter().any(|&e| e == 1));
    let text = std::fs::read_to_string(out.join("scene.toml")).unwrap();
    assert!(matches!(World::from_toml(&text).unwrap(), World::Solid(_)));
}

/// The time-averaged |pitch rate| (about the camera's x axis, rad/s) and |vertical
/// speed| (camera y, m/s) over six seeds' flights of a preset, 5 s each.
fn flight_vertical_motion(name: &str) -> (f64, f64) {
    let (mut pitch, mut climb, mut time) = (0.0, 0.0, 0.0);
    for seed in 1..=6 {
        let tr = presets::preset(name, W, H, seed).unwrap().trajectory;
        let mut left = 5.0f64;
        for s in &tr.segments {
            let d = s.duration.min(left);
            pitch += d * s.angular[0].abs();
            climb += d * s.velocity[1].abs();
            time += d;
            left -= d;
            if left <= 0.0 {
                break;
            }
        }
    }
    (pitch / time, climb / time)
}

#[test]
fn agile_flights_pitch_and_climb_where_level_ones_barely_do() {
    let (level_pitch, level_climb) = flight_vertical_motion("room-flying");
    let (agile_pitch, agile_climb) = flight_vertical_motion("room-flying-agile");
    eprintln!(
        "mean |pitch rate| {level_pitch:.3} vs {agile_pitch:.3} rad/s, \
         mean |vertical speed| {level_climb:.3} vs {agile_climb:.3} m/s"
    );
    assert!(
        agile_pitch > 4.0 * level_pitch,
        "{agile_pitch} vs {level_pitch}"
    );
    assert!(
        agile_climb > 2.0 * level_climb,
        "{agile_climb} vs {level_climb}"
    );
}
