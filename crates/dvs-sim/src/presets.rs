//! Scene presets that mirror what the papers test. Each is seeded: the seed picks shapes,
//! textures, speeds and timings; the layout is scaled to the requested resolution.

use crate::error::{Error, Result};
use crate::motion::{Motion, Segment};
use crate::scene::{Object, Scene, Shape};
use crate::texture::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Names of the presets.
pub const PRESETS: [&str; 7] = [
    "shapes",
    "street",
    "indoor-flying",
    "driving",
    "driving-foe",
    "speed-change",
    "random",
];

fn seg(duration: f64, velocity: [f64; 2], angular: f64, zoom: f64) -> Segment {
    Segment {
        duration,
        velocity,
        angular,
        zoom,
    }
}

fn random_texture(rng: &mut ChaCha8Rng, scale: f64) -> Texture {
    let mean = rng.random_range(0.3..0.7);
    let contrast = rng.random_range(0.4..0.9);
    match rng.random_range(0..4) {
        0 => Texture::ValueNoise {
            scale: scale * rng.random_range(0.5..2.0),
            octaves: 3,
            mean,
            contrast,
        },
        1 => Texture::Stripes {
            period: scale * rng.random_range(0.3..1.0),
            angle: rng.random_range(0.0..std::f64::consts::PI),
            mean,
            contrast,
        },
        2 => Texture::Checker {
            size: scale * rng.random_range(0.2..0.6),
            mean,
            contrast,
        },
        _ => Texture::Blobs {
            count: rng.random_range(20..60),
            radius: scale * rng.random_range(0.1..0.3),
            mean,
            contrast,
        },
    }
}

/// A random piecewise motion: `n` segments of 0.2-0.8 s, translation speed up to
/// `max_speed` px/s in any direction (a tenth of them at rest), rotation up to `max_rot`
/// rad/s and zoom up to `max_zoom` /s. A velocity component is reversed when it would take
/// the position more than `reach` px from `start`, and the zoom when the log scale would
/// leave ±0.5, so the motion stays near where it began.
fn random_motion(
    rng: &mut ChaCha8Rng,
    start: [f64; 2],
    n: usize,
    [max_speed, max_rot, max_zoom]: [f64; 3],
    reach: f64,
) -> Motion {
    let mut log_scale = 0.0;
    let mut at = start;
    let segments = (0..n)
        .map(|_| {
            let duration = rng.random_range(0.2..0.8);
            let speed = if rng.random::<f64>() < 0.1 {
                0.0
            } else {
                max_speed * rng.random::<f64>().sqrt()
            };
            let dir = rng.random_range(0.0..std::f64::consts::TAU);
            let mut velocity = [speed * dir.cos(), speed * dir.sin()];
            for k in 0..2 {
                if (at[k] + velocity[k] * duration - start[k]).abs() > reach {
                    velocity[k] = -velocity[k];
                }
                at[k] += velocity[k] * duration;
            }
            let mut zoom = rng.random_range(-max_zoom..=max_zoom);
            if (log_scale + zoom * duration).abs() > 0.5 {
                zoom = -zoom;
            }
            log_scale += zoom * duration;
            seg(
                duration,
                velocity,
                rng.random_range(-max_rot..=max_rot),
                zoom,
            )
        })
        .collect();
    Motion {
        segments,
        ..Motion::still(start)
    }
}

/// A preset's frame: its width and height in pixels, and `u`, the smaller of the two,
/// the unit its layout is measured in.
#[derive(Debug, Clone, Copy)]
struct Layout {
    w: f64,
    h: f64,
    u: f64,
}

/// Builds preset `name` at `width` x `height`.
pub fn preset(name: &str, width: u16, height: u16, seed: u64) -> Result<Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    let (w, h) = (width as f64, height as f64);
    let layout = Layout { w, h, u: w.min(h) };
    let mut scene = Scene {
        width,
        height,
        seed,
        background: Texture::Constant { value: 0.2 },
        camera: Motion::still([0.0, 0.0]),
        objects: Vec::new(),
    };
    match name {
        "shapes" => shapes(&mut scene, &mut rng, layout),
        "street" => street(&mut scene, &mut rng, layout),
        "indoor-flying" => indoor_flying(&mut scene, &mut rng, layout),
        "driving" | "driving-foe" => driving(&mut scene, layout, name == "driving-foe"),
        "speed-change" => speed_change(&mut scene, &mut rng, layout),
        "random" => random(&mut scene, &mut rng, layout),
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

/// Simple bright shapes on a dark wall, translating and rotating.
fn shapes(scene: &mut Scene, rng: &mut ChaCha8Rng, Layout { w, h, u }: Layout) {
    scene.background = Texture::Constant { value: 0.15 };
    for i in 0..4 {
        let r = u * rng.random_range(0.07..0.13);
        let shape = match i % 3 {
            0 => Shape::Ellipse {
                rx: r,
                ry: r * rng.random_range(0.6..1.0),
            },
            1 => Shape::Rectangle {
                width: 1.6 * r,
                height: 1.2 * r,
            },
            _ => Shape::Polygon {
                points: vec![[0.0, -r], [0.9 * r, 0.7 * r], [-0.9 * r, 0.7 * r]],
            },
        };
        let speed = u * rng.random_range(0.1..0.6);
        let dir = rng.random_range(0.0..std::f64::consts::TAU);
        scene.objects.push(Object {
            shape,
            texture: Texture::Constant {
                value: rng.random_range(0.6..0.9),
            },
            motion: Motion {
                start: [
                    w * rng.random_range(0.2..0.8),
                    h * rng.random_range(0.2..0.8),
                ],
                angle: 0.0,
                scale: 1.0,
                segments: vec![
                    seg(
                        0.5,
                        [speed * dir.cos(), speed * dir.sin()],
                        rng.random_range(-2.0..2.0),
                        0.0,
                    ),
                    seg(
                        0.5,
                        [-speed * dir.sin(), speed * dir.cos()],
                        rng.random_range(-2.0..2.0),
                        0.0,
                    ),
                    seg(1.0, [-speed * dir.cos(), -speed * dir.sin()], 0.0, 0.0),
                ],
                steady: false,
            },
            depth: i as f64,
            visible: None,
        });
    }
}

/// A static camera over a street: cars at different and changing speeds that enter
/// and leave the view, overlapping in depth order.
fn street(scene: &mut Scene, rng: &mut ChaCha8Rng, Layout { w, h, u }: Layout) {
    scene.background = Texture::ValueNoise {
        scale: u * 0.5,
        octaves: 4,
        mean: 0.45,
        contrast: 0.5,
    };
    for i in 0..5 {
        let lane = i % 3;
        let dir = if lane == 1 { -1.0 } else { 1.0 };
        let len = u * rng.random_range(0.25..0.45);
        let slow = u * rng.random_range(0.2..0.5);
        let fast = slow * rng.random_range(3.0..6.0);
        let enter = rng.random_range(-1.2..0.8);
        let x0 = if dir > 0.0 { -len / 2.0 } else { w + len / 2.0 };
        scene.objects.push(Object {
            shape: Shape::Rectangle {
                width: len,
                height: u * 0.16,
            },
            texture: random_texture(rng, u * 0.2),
            motion: Motion {
                start: [x0 - dir * slow * enter, h * (0.35 + 0.2 * lane as f64)],
                angle: 0.0,
                scale: 1.0,
                segments: vec![
                    seg(
                        (enter + rng.random_range(0.3..0.8)).max(0.05),
                        [dir * slow, 0.0],
                        0.0,
                        0.0,
                    ),
                    seg(rng.random_range(0.2..0.4), [dir * fast, 0.0], 0.0, 0.0),
                    seg(f64::INFINITY, [dir * slow * 1.5, 0.0], 0.0, 0.0),
                ],
                steady: false,
            },
            depth: lane as f64 + 0.1 * i as f64,
            visible: Some([enter, 10.0 + enter]),
        });
    }
}

/// A slowly flying camera over a textured room with a few boxes.
fn indoor_flying(scene: &mut Scene, rng: &mut ChaCha8Rng, Layout { w, h, u }: Layout) {
    scene.background = Texture::Blobs {
        count: 400,
        radius: u * 0.05,
        mean: 0.5,
        contrast: 0.8,
    };
    let v = u * 0.25;
    scene.camera = Motion {
        segments: vec![
            seg(0.7, [v, 0.3 * v], 0.15, 0.05),
            seg(0.7, [-0.5 * v, v], -0.2, -0.05),
            seg(f64::INFINITY, [-v, -0.6 * v], 0.1, 0.0),
        ],
        ..Motion::still([0.0, 0.0])
    };
    for i in 0..3 {
        let r = u * rng.random_range(0.08..0.15);
        scene.objects.push(Object {
            shape: Shape::Rectangle {
                width: 2.0 * r,
                height: 1.5 * r,
            },
            texture: random_texture(rng, r),
            motion: Motion::still([w * (0.25 + 0.25 * i as f64), h * rng.random_range(0.3..0.7)]),
            depth: i as f64,
            visible: None,
        });
    }
}

/// Fast forward motion: expansion (zoom) plus sideways drift over a rich texture. In
/// `driving` the expansion centre is the world point first seen at the image centre,
/// so it drifts with the camera's translation: from about 1.5 s on the flow shrinks
/// through zero and turns round, over a texture magnified up to 5 times by 5 s.
/// `driving-foe` keeps the same velocities with a steady camera (`Motion::steady`):
/// the focus of expansion stays put in the image (in the last segment at -v / zoom, 2u
/// left of the centre, out of view), as for a car holding its heading.
fn driving(scene: &mut Scene, Layout { w, h, u }: Layout, foe: bool) {
    scene.background = Texture::ValueNoise {
        scale: u * 0.3,
        octaves: 4,
        mean: 0.5,
        contrast: 0.9,
    };
    scene.camera = Motion {
        segments: vec![
            seg(1.0, [u * 0.8, 0.0], 0.0, 0.35),
            seg(0.5, [u * 1.5, u * 0.1], 0.05, 0.5),
            seg(f64::INFINITY, [u * 0.6, 0.0], 0.0, 0.3),
        ],
        steady: foe,
        ..Motion::still([0.0, 0.0])
    };
    for i in 0..4 {
        scene.objects.push(Object {
            shape: Shape::Rectangle {
                width: u * 0.12,
                height: u * 0.3,
            },
            texture: Texture::Stripes {
                period: u * 0.05,
                angle: 0.0,
                mean: 0.5,
                contrast: 0.9,
            },
            motion: Motion::still([w * (0.1 + 0.27 * i as f64), h * 0.45]),
            depth: i as f64,
            visible: None,
        });
    }
}

/// The same textured objects at speeds varying by more than 10x within a second.
fn speed_change(scene: &mut Scene, rng: &mut ChaCha8Rng, Layout { w, h, u }: Layout) {
    scene.background = Texture::Constant { value: 0.25 };
    let slow = u * 0.05;
    for i in 0..3 {
        scene.objects.push(Object {
            shape: Shape::Ellipse {
                rx: u * 0.12,
                ry: u * 0.09,
            },
            texture: random_texture(rng, u * 0.1),
            motion: Motion {
                start: [w * 0.2, h * (0.25 + 0.25 * i as f64)],
                angle: 0.0,
                scale: 1.0,
                segments: vec![
                    seg(0.4, [slow, 0.0], 0.0, 0.0),
                    seg(0.2, [slow * 15.0, 0.0], 0.0, 0.0),
                    seg(0.4, [-slow, 0.0], 0.0, 0.0),
                    seg(0.15, [-slow * 20.0, 0.0], 0.0, 0.0),
                    seg(f64::INFINITY, [slow, 0.0], 0.0, 0.0),
                ],
                steady: false,
            },
            depth: i as f64,
            visible: None,
        });
    }
}

/// Training scenes: a random textured background under a camera in random motion
/// (translation, rotation, zoom changing every 0.2-0.8 s), with up to four textured
/// objects moving on their own. Every seed is a different world and trajectory.
fn random(scene: &mut Scene, rng: &mut ChaCha8Rng, Layout { w, h, u }: Layout) {
    // Dense textures only: a single stripe orientation would leave the flow along
    // it unobservable. The background tile is 1024 px a side.
    let contrast = rng.random_range(0.5..0.9);
    scene.background = match rng.random_range(0..3) {
        0 => Texture::Blobs {
            count: rng.random_range(2000..8000),
            radius: u * rng.random_range(0.02..0.06),
            mean: 0.5,
            contrast,
        },
        1 => Texture::ValueNoise {
            scale: u * rng.random_range(0.1..0.4),
            octaves: 4,
            mean: 0.5,
            contrast,
        },
        _ => Texture::Checker {
            size: u * rng.random_range(0.08..0.25),
            mean: 0.5,
            contrast,
        },
    };
    scene.camera = random_motion(rng, [0.0, 0.0], 60, [u * 0.6, 0.3, 0.4], u);
    for i in 0..rng.random_range(0..=4) {
        let r = u * rng.random_range(0.06..0.15);
        let shape = if rng.random::<bool>() {
            Shape::Rectangle {
                width: 2.0 * r,
                height: r * rng.random_range(0.8..1.6),
            }
        } else {
            Shape::Ellipse {
                rx: r,
                ry: r * rng.random_range(0.6..1.0),
            }
        };
        let start = [
            w * rng.random_range(0.2..0.8),
            h * rng.random_range(0.2..0.8),
        ];
        scene.objects.push(Object {
            shape,
            texture: random_texture(rng, r),
            motion: random_motion(rng, start, 60, [u * 0.4, 0.5, 0.0], u * 0.3),
            depth: i as f64,
            visible: None,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_worlds_differ_by_seed_and_stay_near_their_start() {
        let a = preset("random", 128, 128, 1).unwrap();
        let b = preset("random", 128, 128, 2).unwrap();
        assert_ne!(a.camera, b.camera);
        assert_ne!(a.background, b.background);
        for sc in [&a, &b] {
            let (mut moving, mut t) = (0, 0.0);
            while t < 20.0 {
                let p = sc.camera.pose(t);
                assert!(
                    p.t.iter().all(|x| x.abs() <= 128.0 + 1e-6),
                    "{t}: {:?}",
                    p.t
                );
                assert!(p.scale.ln().abs() <= 0.5 + 1e-9, "{t}: scale {}", p.scale);
                let v = sc.camera.velocity(t).velocity;
                moving += usize::from(v[0].hypot(v[1]) > 1.0);
                t += 0.05;
            }
            assert!(
                moving > 200,
                "the camera moves most of the time: {moving} of 400"
            );
            for o in &sc.objects {
                let s = o.motion.pose(0.0).t;
                for k in 0..400 {
                    let p = o.motion.pose(k as f64 * 0.05).t;
                    assert!((p[0] - s[0]).abs() <= 0.3 * 128.0 + 1e-6);
                    assert!((p[1] - s[1]).abs() <= 0.3 * 128.0 + 1e-6);
                }
            }
        }
    }
}
