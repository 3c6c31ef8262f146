//! Rendering of a scene at any time, ground-truth flow between any two times, and the
//! sharp edge map.

use crate::motion::{Affine, Pose};
use crate::scene::{Object, Scene};
use crate::texture::Raster;
use dvs_events::{FlowField, Resolution};
use ndarray::Array2;
use rayon::prelude::*;

const BG_TILE: usize = 1024;

/// A scene with its textures rasterised, ready to render.
#[derive(Debug, Clone)]
pub struct Renderer {
    pub scene: Scene,
    bg: Raster,
    objects: Vec<(Object, Raster)>,
    centre: [f64; 2],
    /// The background image when the camera never moves (rendered once, reused by every
    /// sub-step: the background is most of the image in the static-camera presets).
    static_bg: Option<Vec<f32>>,
}

/// Per-render state of one object.
struct Placed<'a> {
    obj: &'a Object,
    tex: &'a Raster,
    /// Image point to texture texel (local frame shifted by half the tile).
    to_tex: Affine,
    /// Image point to the object's local frame.
    to_local: Affine,
    /// Object scale times camera scale: local pixels to image pixels.
    px: f64,
    /// Bounding circle in image coordinates.
    centre: [f64; 2],
    radius: f64,
}

/// Which surface a pixel sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Surface {
    Background,
    Object(usize),
}

impl Renderer {
    pub fn new(scene: Scene) -> Self {
        let bg = scene.background.raster(BG_TILE, scene.seed);
        let mut objects: Vec<(Object, Raster)> = scene
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let size = ((2.0 * o.shape.bound()).ceil() as usize + 4)
                    .next_power_of_two()
                    .clamp(16, 1024);
                let tex = o
                    .texture
                    .raster(size, scene.seed ^ (0xA5A5_0000 + i as u64));
                (o.clone(), tex)
            })
            .collect();
        // Front to back: nearest first; stable, so ties keep the scene's order.
        objects.sort_by(|a, b| a.0.depth.total_cmp(&b.0.depth));
        let centre = [scene.width as f64 / 2.0, scene.height as f64 / 2.0];
        let mut r = Renderer {
            scene,
            bg,
            objects,
            centre,
            static_bg: None,
        };
        let still = r
            .scene
            .camera
            .segments
            .iter()
            .all(|s| s.velocity == [0.0, 0.0] && s.angular == 0.0 && s.zoom == 0.0);
        if still {
            let to_world = r.image_to_world(&r.camera(0.0));
            let w = r.scene.width as usize;
            let img = (0..w * r.scene.height as usize)
                .map(|k| {
                    let q = to_world.apply([(k % w) as f64 + 0.5, (k / w) as f64 + 0.5]);
                    r.bg.sample(q[0], q[1])
                })
                .collect();
            r.static_bg = Some(img);
        }
        r
    }

    pub fn resolution(&self) -> Resolution {
        Resolution::new(self.scene.width, self.scene.height)
    }

    fn camera(&self, t: f64) -> Pose {
        self.scene.camera.pose(t)
    }

    /// Image point of a world point at camera pose `cam`.
    #[inline]
    fn to_image(&self, cam: &Pose, w: [f64; 2]) -> [f64; 2] {
        let q = cam.apply([w[0] - self.centre[0], w[1] - self.centre[1]]);
        [q[0] + self.centre[0], q[1] + self.centre[1]]
    }

    #[inline]
    fn to_world(&self, cam: &Pose, p: [f64; 2]) -> [f64; 2] {
        let q = cam.invert([p[0] - self.centre[0], p[1] - self.centre[1]]);
        [q[0] + self.centre[0], q[1] + self.centre[1]]
    }

    /// Image point to world point at camera pose `cam`, as an affine map.
    fn image_to_world(&self, cam: &Pose) -> Affine {
        let c = self.centre;
        let shift = |d: [f64; 2]| Affine {
            m: [1.0, 0.0, 0.0, 1.0],
            t: d,
        };
        shift(c)
            .then_after(&cam.inverse_affine())
            .then_after(&shift([-c[0], -c[1]]))
    }

    fn placed(&self, t: f64, cam: &Pose) -> Vec<Placed<'_>> {
        let to_world = self.image_to_world(cam);
        self.objects
            .iter()
            .filter(|(o, _)| o.visible_at(t))
            .map(|(o, tex)| {
                let pose = o.motion.pose(t);
                let to_local = pose.inverse_affine().then_after(&to_world);
                let half = tex.size as f64 / 2.0;
                let mut to_tex = to_local;
                to_tex.t = [to_tex.t[0] + half, to_tex.t[1] + half];
                Placed {
                    obj: o,
                    tex,
                    to_tex,
                    to_local,
                    px: pose.scale * cam.scale,
                    centre: self.to_image(cam, pose.t),
                    radius: o.shape.bound() * pose.scale * cam.scale + 1.0,
                }
            })
            .collect()
    }

    /// Intensity in [0, 1] of image point `p` (pixel centres at half-integers).
    #[inline]
    fn shade(&self, placed: &[Placed<'_>], to_world: &Affine, p: [f64; 2], k: usize) -> f32 {
        let mut colour = 0f32;
        let mut left = 1f32;
        for o in placed {
            let (dx, dy) = (p[0] - o.centre[0], p[1] - o.centre[1]);
            if dx * dx + dy * dy > o.radius * o.radius {
                continue;
            }
            let l = o.to_local.apply(p);
            let d = o.obj.shape.signed_distance(l) * o.px;
            let cover = (0.5 - d).clamp(0.0, 1.0) as f32;
            if cover > 0.0 {
                let q = o.to_tex.apply(p);
                colour += left * cover * o.tex.sample(q[0], q[1]);
                left *= 1.0 - cover;
                if left < 1e-4 {
                    return colour;
                }
            }
        }
        let bg = match &self.static_bg {
            Some(img) => img[k],
            None => {
                let w = to_world.apply(p);
                self.bg.sample(w[0], w[1])
            }
        };
        colour + left * bg
    }

    /// Renders the intensity image at `t` seconds into `out` (row-major, H x W), in parallel
    /// over rows on the current rayon pool.
    pub fn render_into(&self, t: f64, out: &mut [f32]) {
        self.render_rows(t, out, |_, _| 0.0);
    }

    /// Renders row by row and hands each finished row to `f` (row index, the row's
    /// intensities, to be transformed in place); returns the largest value `f` returned.
    /// Lets the pixel model take its log and step size in the same pass as the render.
    pub fn render_rows<F>(&self, t: f64, out: &mut [f32], f: F) -> f32
    where
        F: Fn(usize, &mut [f32]) -> f32 + Sync,
    {
        let cam = self.camera(t);
        let placed = self.placed(t, &cam);
        let to_world = self.image_to_world(&cam);
        let w = self.scene.width as usize;
        out.par_chunks_mut(w)
            .enumerate()
            .map(|(y, row)| {
                for (x, v) in row.iter_mut().enumerate() {
                    *v = self.shade(
                        &placed,
                        &to_world,
                        [x as f64 + 0.5, y as f64 + 0.5],
                        y * w + x,
                    );
                }
                f(y, row)
            })
            .reduce(|| 0.0, f32::max)
    }

    /// The intensity image at `t`, shape (H, W).
    pub fn render(&self, t: f64) -> Array2<f32> {
        let (w, h) = (self.scene.width as usize, self.scene.height as usize);
        let mut v = vec![0f32; w * h];
        self.render_into(t, &mut v);
        Array2::from_shape_vec((h, w), v).unwrap_or_else(|_| Array2::zeros((h, w)))
    }

    /// The surface seen at image point `p`: the nearest object covering it, else background.
    fn surface(&self, placed: &[Placed<'_>], cam: &Pose, p: [f64; 2]) -> (Surface, [f64; 2]) {
        for (i, o) in placed.iter().enumerate() {
            let l = o.to_local.apply(p);
            if o.obj.shape.signed_distance(l) <= 0.0 {
                return (Surface::Object(i), l);
            }
        }
        (Surface::Background, self.to_world(cam, p))
    }

    /// Ground-truth flow from `t0` to `t1`: the displacement in pixels of the surface point
    /// seen at each pixel centre at `t0`. Invalid pixels (the point leaves the view, is
    /// hidden at `t1`, or its object vanishes) are NaN.
    pub fn flow(&self, t0: f64, t1: f64) -> FlowField {
        let (w, h) = (self.scene.width as usize, self.scene.height as usize);
        let (c0, c1) = (self.camera(t0), self.camera(t1));
        let (p0, p1) = (self.placed(t0, &c0), self.placed(t1, &c1));
        let mut u = vec![f32::NAN; w * h];
        let mut v = vec![f32::NAN; w * h];
        u.par_chunks_mut(w)
            .zip(v.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (ur, vr))| {
                for x in 0..w {
                    let p = [x as f64 + 0.5, y as f64 + 0.5];
                    let (s, l) = self.surface(&p0, &c0, p);
                    let q = match s {
                        Surface::Background => self.to_image(&c1, l),
                        Surface::Object(i) => {
                            let obj = p0[i].obj;
                            if !obj.visible_at(t1) {
                                continue;
                            }
                            self.to_image(&c1, obj.motion.pose(t1).apply(l))
                        }
                    };
                    if !(q[0] >= 0.0 && q[1] >= 0.0 && q[0] < w as f64 && q[1] < h as f64) {
                        continue;
                    }
                    // Occlusion: the same surface must be in front at t1.
                    let (s1, _) = self.surface(&p1, &c1, q);
                    let same = match (s, s1) {
                        (Surface::Background, Surface::Background) => true,
                        (Surface::Object(i), Surface::Object(j)) => {
                            std::ptr::eq(p0[i].obj, p1[j].obj)
                        }
                        _ => false,
                    };
                    if same {
                        ur[x] = (q[0] - p[0]) as f32;
                        vr[x] = (q[1] - p[1]) as f32;
                    }
                }
            });
        let to_us = |t: f64| (t * 1e6).round() as i64;
        FlowField {
            t0: to_us(t0),
            t1: to_us(t1),
            u: Array2::from_shape_vec((h, w), u).unwrap_or_else(|_| Array2::zeros((h, w))),
            v: Array2::from_shape_vec((h, w), v).unwrap_or_else(|_| Array2::zeros((h, w))),
        }
    }

    /// The sharp edge map at `t` (see [`edges`]).
    pub fn edge_map(&self, t: f64, threshold: f32) -> Array2<bool> {
        edges(&self.render(t), threshold)
    }
}

/// Pixels of an intensity image where the log intensity `ln(255 I + 1)` changes by more
/// than `threshold` per pixel (central differences).
pub(crate) fn edges(intensity: &Array2<f32>, threshold: f32) -> Array2<bool> {
    let img = intensity.mapv(|i| (255.0 * i + 1.0).ln());
    let (h, w) = img.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        let gx = (img[[y, (x + 1).min(w - 1)]] - img[[y, x.saturating_sub(1)]]) * 0.5;
        let gy = (img[[(y + 1).min(h - 1), x]] - img[[y.saturating_sub(1), x]]) * 0.5;
        (gx * gx + gy * gy).sqrt() > threshold
    })
}
