//! 3-D scene presets, seeded (the seed picks layout, textures and trajectory) and seen by
//! a DAVIS346-like camera scaled to the requested resolution ([`Intrinsics::davis346`]).
//!
//! - `room-flying`: a 6 x 6 x 3 m room with posters on textured walls, a textured floor
//!   and furniture; a drone-like flight at 0.2-1.5 m/s turning at up to 60 °/s, kept
//!   inside the room (MVSEC's indoor_flying).
//! - `room-flying-agile` (ours, for training): the same rooms, flown as a pilot who also
//!   climbs, dives and pitches: vertical motion as common and as fast as the turns (the
//!   shipped network, trained on `room-flying` alone, never learnt vertical flow).
//! - `street-driving`: a grid of city blocks (facades, pavements, parked cars, lane
//!   marks) driven at 5-15 m/s with 90° turns at crossings, oncoming cars, and a car hood
//!   over the lowest rows that makes no events (MVSEC's outdoor_day).
//! - `rotation`: a textured room seen from its centre under pure rotation whose speed
//!   ramps from 20 to 230 °/s (the Event Camera Dataset's `*_rotation`).
//! - `speed-change-3d`: a still camera before a wall; three boxes crossing the view at
//!   speeds that change more than 10x within a second.

use super::geometry::{Attitude, Pose3, V3, add, norm, scale};
use super::trajectory::{Trajectory, Twist};
use super::{Body, Intrinsics, Scene3d, Solid};
use crate::error::{Error, Result};
use crate::texture::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

/// Names of the 3-D presets.
pub const PRESETS: [&str; 5] = [
    "room-flying",
    "room-flying-agile",
    "street-driving",
    "rotation",
    "speed-change-3d",
];

/// Seconds of trajectory a preset plans (the last segment then holds still).
const PLAN_S: f64 = 30.0;

fn twist(duration: f64, velocity: V3, angular: V3) -> Twist {
    Twist {
        duration,
        velocity,
        angular,
    }
}

/// Value noise with detail over `octaves` halvings from `scale` texels: a surface the
/// camera approaches keeps showing edges.
fn noise(scale: f64, mean: f64, contrast: f64) -> Texture {
    Texture::ValueNoise {
        scale,
        octaves: 7,
        mean,
        contrast,
    }
}

/// A rich texture of random kind (posters, furniture, cars).
fn rich(rng: &mut ChaCha8Rng, cell: f64) -> Texture {
    let contrast = rng.random_range(0.3..0.6);
    let mean = rng.random_range(0.35..0.65);
    match rng.random_range(0..4) {
        0 => Texture::Checker {
            size: cell,
            mean,
            contrast,
        },
        1 => Texture::Stripes {
            period: cell,
            angle: rng.random_range(0.0..PI),
            mean,
            contrast,
        },
        2 => Texture::Blobs {
            count: rng.random_range(150..400),
            radius: cell * 0.5,
            mean,
            contrast,
        },
        _ => noise(cell * 4.0, mean, contrast),
    }
}

/// A rectangle at `centre` whose face (normal) points along `attitude`'s optical axis.
fn quad(size: [f64; 2], centre: V3, attitude: Attitude, texture: Texture, texel_m: f64) -> Body {
    Body {
        solid: Solid::Quad { size },
        texture,
        texel_m,
        motion: Trajectory::still(centre, attitude),
        attached: false,
    }
}

/// A box standing on the floor (z = 0) at `(x, y)`, turned by `yaw`.
fn block(size: V3, x: f64, y: f64, yaw: f64, texture: Texture, texel_m: f64) -> Body {
    // Attitude with pitch pi/2 puts local z up: size is (along, across, height).
    let att = Attitude {
        yaw,
        pitch: FRAC_PI_2,
        roll: 0.0,
    };
    Body {
        solid: Solid::Cuboid {
            size: [size[1], size[0], size[2]],
        },
        texture,
        texel_m,
        motion: Trajectory::still([x, y, size[2] / 2.0], att),
        attached: false,
    }
}

/// Facing directions of the faces of a room's walls, floor and ceiling (into the room).
fn facing(yaw: f64) -> Attitude {
    Attitude {
        yaw,
        pitch: 0.0,
        roll: 0.0,
    }
}
const UP: Attitude = Attitude {
    yaw: 0.0,
    pitch: FRAC_PI_2,
    roll: 0.0,
};
const DOWN: Attitude = Attitude {
    yaw: 0.0,
    pitch: -FRAC_PI_2,
    roll: 0.0,
};

/// The walls, floor and ceiling of a room `[0, sx] x [0, sy] x [0, sz]`, with `posters`
/// on the walls.
fn room(rng: &mut ChaCha8Rng, sx: f64, sy: f64, sz: f64, posters: usize) -> Vec<Body> {
    let t = 0.004;
    let wall = |rng: &mut ChaCha8Rng| {
        noise(
            60.0,
            rng.random_range(0.5..0.7),
            rng.random_range(0.12..0.25),
        )
    };
    let mut out = vec![
        quad([sx, sy], [sx / 2.0, sy / 2.0, 0.0], UP, rich(rng, 40.0), t),
        quad([sx, sy], [sx / 2.0, sy / 2.0, sz], DOWN, wall(rng), t),
        quad(
            [sy, sz],
            [0.0, sy / 2.0, sz / 2.0],
            facing(0.0),
            wall(rng),
            t,
        ),
        quad([sy, sz], [sx, sy / 2.0, sz / 2.0], facing(PI), wall(rng), t),
        quad(
            [sx, sz],
            [sx / 2.0, 0.0, sz / 2.0],
            facing(FRAC_PI_2),
            wall(rng),
            t,
        ),
        quad(
            [sx, sz],
            [sx / 2.0, sy, sz / 2.0],
            facing(-FRAC_PI_2),
            wall(rng),
            t,
        ),
    ];
    for k in 0..posters {
        // Each poster its own distance from the wall, so overlapping ones do not fight.
        let gap = 0.005 + 0.004 * k as f64;
        let (w, h) = (rng.random_range(0.5..1.4), rng.random_range(0.5..1.2));
        let z = rng.random_range(0.3 + h / 2.0..sz - 0.2 - h / 2.0);
        let side = rng.random_range(0..4);
        let along =
            |len: f64, rng: &mut ChaCha8Rng| rng.random_range(0.3 + w / 2.0..len - 0.3 - w / 2.0);
        let (centre, yaw) = match side {
            0 => ([gap, along(sy, rng), z], 0.0),
            1 => ([sx - gap, along(sy, rng), z], PI),
            2 => ([along(sx, rng), gap, z], FRAC_PI_2),
            _ => ([along(sx, rng), sy - gap, z], -FRAC_PI_2),
        };
        let cell = rng.random_range(15.0..40.0);
        out.push(quad([w, h], centre, facing(yaw), rich(rng, cell), 0.003));
    }
    out
}

/// Builds 3-D preset `name` at `width` x `height`.
pub fn preset(name: &str, width: u16, height: u16, seed: u64) -> Result<Scene3d> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3D5E_ED00);
    let camera = Intrinsics::davis346(width, height);
    let mut scene = Scene3d {
        camera,
        seed,
        sky: 0.7,
        trajectory: Trajectory::still([0.0; 3], Attitude::default()),
        bodies: Vec::new(),
    };
    match name {
        "room-flying" | "room-flying-agile" => {
            let (sx, sy, sz) = (6.0, 6.0, 3.0);
            scene.bodies = room(&mut rng, sx, sy, sz, 10);
            let mut furniture = Vec::new();
            for _ in 0..rng.random_range(3..6) {
                let size = [
                    rng.random_range(0.4..1.5),
                    rng.random_range(0.4..1.0),
                    rng.random_range(0.4..1.3),
                ];
                let (x, y) = (
                    rng.random_range(0.6..sx - 0.6),
                    rng.random_range(0.6..sy - 0.6),
                );
                let cell = rng.random_range(10.0..30.0);
                let tex = rich(&mut rng, cell);
                scene
                    .bodies
                    .push(block(size, x, y, rng.random_range(0.0..PI), tex, 0.004));
                furniture.push(Obstacle {
                    x,
                    y,
                    radius: 0.5 * size[0].hypot(size[1]) + 0.3,
                    top: size[2] + 0.3,
                });
            }
            let pilot = if name == "room-flying" {
                Pilot::LEVEL
            } else {
                Pilot::AGILE
            };
            scene.trajectory = flight(&mut rng, [sx, sy, sz], &furniture, pilot);
        }
        "street-driving" => street(&mut rng, &mut scene),
        "rotation" => {
            scene.bodies = room(&mut rng, 4.0, 4.0, 3.0, 14);
            let start = Attitude {
                yaw: rng.random_range(0.0..2.0 * PI),
                pitch: rng.random_range(-0.2..0.2),
                roll: 0.0,
            };
            let mut segments = Vec::new();
            for k in 0..10 {
                // Speed ramps over 5 s; the axis turns between segments.
                let speed = (20.0 + 23.0 * k as f64).to_radians();
                let axis = [
                    rng.random_range(-0.3..0.3),
                    if k % 2 == 0 { 1.0 } else { -1.0 },
                    rng.random_range(-0.3..0.3),
                ];
                segments.push(twist(0.5, [0.0; 3], scale(axis, speed / norm(axis))));
            }
            segments.push(twist(f64::INFINITY, [0.0; 3], [0.0; 3]));
            scene.trajectory = Trajectory {
                position: [2.0, 2.0, 1.5],
                attitude: start,
                segments,
            };
        }
        "speed-change-3d" => {
            scene.bodies.push(quad(
                [12.0, 8.0],
                [6.0, 0.0, 1.5],
                facing(PI),
                noise(80.0, 0.4, 0.5),
                0.01,
            ));
            scene.trajectory = Trajectory::still([0.0, 0.0, 1.5], Attitude::default());
            for i in 0..3 {
                let depth = 2.0 + 0.8 * i as f64;
                let slow = 0.15;
                let cell = rng.random_range(10.0..25.0);
                let mut b = block(
                    [0.6, 0.5, 0.5],
                    depth,
                    1.2,
                    0.0,
                    rich(&mut rng, cell),
                    0.004,
                );
                b.motion.position[2] = 0.9 + 0.5 * i as f64;
                // Moving along world -y: image right.
                let v = |k: f64| [0.0, -slow * k, 0.0];
                b.motion.segments = [
                    (0.4, v(1.0)),
                    (0.2, v(15.0)),
                    (0.4, v(-1.0)),
                    (0.15, v(-20.0)),
                    (f64::INFINITY, v(1.0)),
                ]
                .map(|(d, w)| world_twist(&b.motion.start(), d, w))
                .to_vec();
                scene.bodies.push(b);
            }
        }
        _ => {
            return Err(Error::UnknownPreset {
                name: name.to_string(),
                known: PRESETS.join(", "),
            });
        }
    }
    scene.validate()?;
    Ok(scene)
}

/// A segment of world-frame velocity `v` for a body that does not turn (its twist in its
/// own axes).
fn world_twist(pose: &Pose3, duration: f64, v: V3) -> Twist {
    twist(duration, pose.r.apply_t(v), [0.0; 3])
}

/// Room a flight keeps from a piece of furniture: a vertical cylinder up to `top`.
struct Obstacle {
    x: f64,
    y: f64,
    radius: f64,
    top: f64,
}

impl Obstacle {
    fn clear(&self, p: V3) -> bool {
        p[2] > self.top || (p[0] - self.x).hypot(p[1] - self.y) > self.radius
    }
}

/// How a flight moves: the vertical share of a segment's direction of travel in the camera
/// frame (its horizontal ones are up to 1), and the largest pitch, yaw and roll rates,
/// rad/s.
#[derive(Clone, Copy)]
struct Pilot {
    vertical: f64,
    rates: V3,
}

impl Pilot {
    /// `room-flying`: mostly level travel, turning about the vertical axis.
    const LEVEL: Pilot = Pilot {
        vertical: 0.3,
        rates: [0.1, 1.05, 0.1],
    };
    /// `room-flying-agile`: climbs and dives as steep as level travel, pitching as fast as
    /// turning.
    const AGILE: Pilot = Pilot {
        vertical: 1.0,
        rates: [1.05, 1.05, 0.3],
    };
}

/// A drone-like flight in a room `[0, s]`: segments of 0.3-0.8 s, speed 0.2-1.5 m/s along
/// a random direction of the camera frame (mostly level for [`Pilot::LEVEL`]), yaw rate up
/// to 60 °/s and pitch and roll rates up to 6 °/s (for [`Pilot::LEVEL`]; `pilot.rates`),
/// slow values likelier than fast ones; each segment is redrawn until it ends at least 0.8 m from every
/// wall, 0.5 m above the floor and 0.5 m below the ceiling, looking at most 35° up or down
/// and rolled at most 20°, its path (sampled at quarters) 0.3 m clear of the furniture,
/// else the camera hovers and turns. The start, too, is clear of the furniture.
fn flight(rng: &mut ChaCha8Rng, s: V3, obstacles: &[Obstacle], pilot: Pilot) -> Trajectory {
    let clear = |p: V3| obstacles.iter().all(|o| o.clear(p));
    let mut position = [0.0; 3];
    for _ in 0..100 {
        position = [
            rng.random_range(1.5..s[0] - 1.5),
            rng.random_range(1.5..s[1] - 1.5),
            rng.random_range(1.0..1.8),
        ];
        if clear(position) {
            break;
        }
    }
    let mut tr = Trajectory {
        position,
        attitude: Attitude {
            yaw: rng.random_range(0.0..2.0 * PI),
            pitch: rng.random_range(-0.35..-0.1),
            roll: 0.0,
        },
        segments: Vec::new(),
    };
    let mut pose = tr.start();
    let inside = |p: &Pose3| {
        let t = p.t;
        let fwd = p.r.column(2);
        let right = p.r.column(0);
        t[0] > 0.8
            && t[0] < s[0] - 0.8
            && t[1] > 0.8
            && t[1] < s[1] - 0.8
            && t[2] > 0.5
            && t[2] < s[2] - 0.5
            && fwd[2].abs() < 35f64.to_radians().sin()
            && right[2].abs() < 20f64.to_radians().sin()
    };
    let mut planned = 0.0;
    while planned < PLAN_S {
        let d = rng.random_range(0.3..0.8);
        let mut chosen = None;
        for _ in 0..30 {
            let dir = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-pilot.vertical..pilot.vertical),
                rng.random_range(-1.0..1.0),
            ];
            // Mostly slow, now and then fast: speed 0.2 + 1.3 u² m/s, yaw rate 60 u³ °/s
            // (u uniform), as a pilot flies a room (MVSEC's indoor_flying moves about 1 px
            // per frame at 346 x 260 for most of its length).
            let u: f64 = rng.random_range(0.0..1.0);
            let v = scale(dir, (0.2 + 1.3 * u * u) / norm(dir).max(1e-9));
            let cube = |a: f64| a * a * a;
            let w = pilot.rates.map(|r| r * cube(rng.random_range(-1.0..1.0)));
            let end = pose.advance(v, w, d);
            let path_clear = (1..=4).all(|k| clear(pose.advance(v, w, d * f64::from(k) / 4.0).t));
            if inside(&end) && path_clear {
                chosen = Some((v, w, end));
                break;
            }
        }
        // Hover, turning back toward level.
        let (v, w, end) = chosen.unwrap_or_else(|| {
            let right = pose.r.column(0);
            let fwd = pose.r.column(2);
            let w = [fwd[2] * 0.8, 0.8, -right[2] * 0.8];
            ([0.0; 3], w, pose.advance([0.0; 3], w, d))
        });
        tr.segments.push(twist(d, v, w));
        pose = end;
        planned += d;
    }
    tr.segments.push(twist(f64::INFINITY, [0.0; 3], [0.0; 3]));
    tr
}

/// The side of a street-driving block of buildings, m.
const BLOCK: f64 = 36.0;

/// The street grid: blocks of buildings `BLOCK` m a side between streets `STREET` m wide;
/// the car drives on the right half of each street's centre line.
fn street(rng: &mut ChaCha8Rng, scene: &mut Scene3d) {
    const STREET: f64 = 14.0;
    const N: i32 = 3;
    let pitch = BLOCK + STREET;
    let extent = pitch * f64::from(N);
    let t = 0.02;
    // Palettes: bodies of one look share a raster (each face shows another part of it).
    let facades: Vec<Texture> = (0..6)
        .map(|k| {
            if k % 2 == 0 {
                Texture::Checker {
                    size: rng.random_range(20.0..45.0),
                    mean: rng.random_range(0.4..0.6),
                    contrast: rng.random_range(0.25..0.45),
                }
            } else {
                noise(
                    rng.random_range(15.0..40.0),
                    0.5,
                    rng.random_range(0.25..0.45),
                )
            }
        })
        .collect();
    let paints: Vec<Texture> = (0..6)
        .map(|_| {
            let cell = rng.random_range(6.0..14.0);
            rich(rng, cell)
        })
        .collect();
    // Ground: asphalt, with pavement slabs along every block.
    scene.bodies.push(quad(
        [2.0 * extent, 2.0 * extent],
        [0.0, 0.0, 0.0],
        UP,
        noise(40.0, 0.35, 0.3),
        t,
    ));
    for i in -N..N {
        for j in -N..N {
            // Block centre: streets run along x = k pitch and y = k pitch.
            let (cx, cy) = ((f64::from(i) + 0.5) * pitch, (f64::from(j) + 0.5) * pitch);
            scene.bodies.push(quad(
                [BLOCK, BLOCK],
                [cx, cy, 0.02],
                UP,
                Texture::Checker {
                    size: 25.0,
                    mean: 0.55,
                    contrast: 0.2,
                },
                t,
            ));
            // Two to four buildings per block, set back 3 m from the kerb.
            let inner = BLOCK - 6.0;
            let split = rng.random_range(0.3..0.7) * inner;
            for (x0, len) in [(0.0, split), (split, inner - split)] {
                let h = rng.random_range(6.0..22.0);
                let bx = cx - inner / 2.0 + x0 + len / 2.0;
                let facade = facades[rng.random_range(0..facades.len())].clone();
                scene
                    .bodies
                    .push(block([len - 0.5, inner, h], bx, cy, 0.0, facade, 0.06));
            }
            kerbside(rng, scene, (cx, cy), &paints);
        }
    }
    centre_lines(scene, pitch, N);
    scene.trajectory = drive(rng, pitch, N);
    oncoming_cars(rng, scene, &paints);
    hood(scene);
}

/// Along each of the block's four kerbs: parked cars in the street and poles
/// (lamp posts, trees) on the pavement, which keep a drive making events
/// between the buildings' edges.
fn kerbside(rng: &mut ChaCha8Rng, scene: &mut Scene3d, (cx, cy): (f64, f64), paints: &[Texture]) {
    for (dx, dy) in [(0.0, -1.0), (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)] {
        let along_x = dx == 0.0;
        let yaw = if along_x { 0.0 } else { FRAC_PI_2 };
        let at = |s: f64, out: f64| {
            let edge = BLOCK / 2.0 + out;
            if along_x {
                (cx + s, cy + dy * edge)
            } else {
                (cx + dx * edge, cy + s)
            }
        };
        let mut s = -BLOCK / 2.0 + rng.random_range(1.0..6.0);
        while s < BLOCK / 2.0 - 5.0 {
            let tex = paints[rng.random_range(0..paints.len())].clone();
            let (x, y) = at(s + 2.1, 1.2);
            scene
                .bodies
                .push(block([4.2, 1.8, 1.5], x, y, yaw, tex, 0.02));
            s += rng.random_range(5.0..14.0);
        }
        let mut s = -BLOCK / 2.0 + rng.random_range(1.0..4.0);
        while s < BLOCK / 2.0 - 1.0 {
            let (x, y) = at(s, -1.5);
            let tex = paints[rng.random_range(0..paints.len())].clone();
            scene.bodies.push(block(
                [0.3, 0.3, rng.random_range(3.0..6.0)],
                x,
                y,
                yaw,
                tex,
                0.01,
            ));
            s += rng.random_range(4.0..8.0);
        }
    }
}

/// Dashed centre lines along every street: one strip each, its dashes a stripe texture.
fn centre_lines(scene: &mut Scene3d, pitch: f64, n: i32) {
    let extent = pitch * f64::from(n);
    for k in -n..=n {
        let c = f64::from(k) * pitch;
        for (x, y, yaw) in [(0.0, c, 0.0), (c, 0.0, FRAC_PI_2)] {
            let mut b = quad(
                [2.0 * extent, 0.15],
                [x, y, 0.01],
                UP,
                Texture::Stripes {
                    period: 60.0,
                    angle: 0.0,
                    mean: 0.6,
                    contrast: 0.6,
                },
                0.1,
            );
            b.motion.attitude.yaw = yaw;
            scene.bodies.push(b);
        }
    }
}

/// Oncoming cars, each holding its lane at its own speed from a point ahead.
fn oncoming_cars(rng: &mut ChaCha8Rng, scene: &mut Scene3d, paints: &[Texture]) {
    let start = scene.trajectory.start();
    let fwd = start.r.column(2);
    for k in 0..3 {
        let ahead = 30.0 + 25.0 * k as f64;
        let left = [fwd[1], -fwd[0], 0.0];
        let p = add(add(start.t, scale(fwd, ahead)), scale(left, -3.5));
        let yaw = fwd[1].atan2(fwd[0]) + PI;
        let tex = paints[k % paints.len()].clone();
        let mut car = block([4.4, 1.9, 1.5], p[0], p[1], yaw, tex, 0.02);
        let speed = rng.random_range(6.0..12.0);
        let v = scale(fwd, -speed);
        car.motion.segments = vec![world_twist(&car.motion.start(), f64::INFINITY, v)];
        scene.bodies.push(car);
    }
}

/// The car's hood: a dark plane fixed to the camera over the lowest sixth of the rows.
fn hood(scene: &mut Scene3d) {
    let k = scene.camera;
    // Its edge between two pixel rows, so that no pixel centre sits on it.
    let top = ((f64::from(k.height) * 5.0 / 6.0).round() - 0.5 - k.cy) / k.fy;
    let bottom = (f64::from(k.height) - k.cy) / k.fy + 0.5;
    let half_w = (f64::from(k.width) / k.fx).max(1.0) + 1.0;
    scene.bodies.push(Body {
        solid: Solid::Quad {
            size: [2.0 * half_w, bottom - top],
        },
        texture: Texture::Constant { value: 0.12 },
        texel_m: 0.05,
        // Identity attitude in the camera frame: yaw and pitch of pi/2 map local axes
        // onto the camera's.
        motion: Trajectory::still(
            [0.0, (top + bottom) / 2.0, 1.0],
            Attitude {
                yaw: FRAC_PI_2,
                pitch: FRAC_PI_2,
                roll: 0.0,
            },
        ),
        attached: true,
    });
}

/// A drive through the grid: the camera 1.4 m above the road, level, 3.5 m right of a
/// street's centre line. Each stretch to the next crossing is driven at 5-15 m/s; before a
/// turn the car slows to 6 m/s over the last 8 m and turns 90° on an arc about the
/// corner (centre-line radius 7 m), left, right or straight on, never out of the grid.
fn drive(rng: &mut ChaCha8Rng, pitch: f64, n: i32) -> Trajectory {
    let (lane, radius, slow) = (3.5, 7.0, 6.0);
    let limit = f64::from(n - 1) * pitch;
    let dot2 = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
    let step = |p: [f64; 2], h: [f64; 2], d: f64| [p[0] + d * h[0], p[1] + d * h[1]];
    // On the centre line of the street y = 0, heading +x (its right is -y).
    let (mut p, mut h) = ([-limit + 10.0, 0.0], [1.0, 0.0]);
    let mut tr = Trajectory {
        position: [p[0], p[1] - lane, 1.4],
        attitude: Attitude::default(),
        segments: Vec::new(),
    };
    let inside = |q: [f64; 2]| q[0].abs() <= limit + 1e-6 && q[1].abs() <= limit + 1e-6;
    let mut planned = 0.0;
    while planned < PLAN_S {
        let a = dot2(p, h);
        let c = pitch * ((a + radius + 1.0) / pitch).ceil();
        let x = step(p, h, c - a);
        let left = [-h[1], h[0]];
        let right = [h[1], -h[0]];
        let options: Vec<(i32, [f64; 2])> = [(0, h), (1, left), (-1, right)]
            .into_iter()
            .filter(|(_, d)| inside(step(x, *d, pitch)))
            .collect();
        let (turn, new_h) = if options.is_empty() {
            (0, h)
        } else {
            options[rng.random_range(0..options.len())]
        };
        let speed = rng.random_range(5.0..15.0);
        let mut push = |d: f64, v: f64, w: f64| {
            if d > 0.0 {
                tr.segments
                    .push(twist(d / v, [0.0, 0.0, v], [0.0, w * v, 0.0]));
                planned += d / v;
            }
        };
        if turn == 0 {
            push(c - a + radius, speed, 0.0);
        } else {
            let brake = (c - a - radius).min(8.0);
            push(c - a - radius - brake, speed, 0.0);
            push(brake, slow, 0.0);
            // Arc radius in the right lane; camera +y is down, so a left turn is -y.
            let r = if turn > 0 {
                radius + lane
            } else {
                radius - lane
            };
            push(FRAC_PI_2 * r, slow, -f64::from(turn) / r);
        }
        p = step(x, new_h, radius);
        h = new_h;
    }
    tr.segments.push(twist(f64::INFINITY, [0.0; 3], [0.0; 3]));
    tr
}
