//! Scene presets that mirror what the papers test. Each is seeded: the seed picks shapes,
//! textures, speeds and timings; the layout is scaled to the requested resolution.

use crate::error::{Error, Result};
use crate::motion::{Motion, Segment};
use crate::scene::{Object, Scene, Shape};
use crate::texture::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Names of the presets.
pub const PRESETS: [&str; 5] = [
    "shapes",
    "street",
    "indoor-flying",
    "driving",
    "speed-change",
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

/// Builds preset `name` at `width` x `height`.
pub fn preset(name: &str, width: u16, height: u16, seed: u64) -> Result<Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    let (w, h) = (width as f64, height as f64);
    let u = w.min(h); // layout unit
    let mut scene = Scene {
        width,
        height,
        seed,
        background: Texture::Constant { value: 0.2 },
        camera: Motion::still([0.0, 0.0]),
        objects: Vec::new(),
    };
    match name {
        // Simple bright shapes on a dark wall, translating and rotating.
        "shapes" => {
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
                    },
                    depth: i as f64,
                    visible: None,
                });
            }
        }
        // A static camera over a street: cars at different and changing speeds that enter
        // and leave the view, overlapping in depth order.
        "street" => {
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
                    texture: random_texture(&mut rng, u * 0.2),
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
                    },
                    depth: lane as f64 + 0.1 * i as f64,
                    visible: Some([enter, 10.0 + enter]),
                });
            }
        }
        // A slowly flying camera over a textured room with a few boxes.
        "indoor-flying" => {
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
                    texture: random_texture(&mut rng, r),
                    motion: Motion::still([
                        w * (0.25 + 0.25 * i as f64),
                        h * rng.random_range(0.3..0.7),
                    ]),
                    depth: i as f64,
                    visible: None,
                });
            }
        }
        // Fast forward motion: expansion (zoom) plus sideways drift over a rich texture.
        "driving" => {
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
        // The same textured objects at speeds varying by more than 10x within a second.
        "speed-change" => {
            scene.background = Texture::Constant { value: 0.25 };
            let slow = u * 0.05;
            for i in 0..3 {
                scene.objects.push(Object {
                    shape: Shape::Ellipse {
                        rx: u * 0.12,
                        ry: u * 0.09,
                    },
                    texture: random_texture(&mut rng, u * 0.1),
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
                    },
                    depth: i as f64,
                    visible: None,
                });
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
