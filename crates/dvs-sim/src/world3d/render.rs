//! Ray casting of a [`Scene3d`]: intensity, depth and ground-truth flow at any time.

use super::geometry::{Pose3, Rot, V3, add, cross, dot, norm, scale, sub};
use super::mip::Mip;
use super::{Intrinsics, Scene3d, Solid};
use dvs_events::{FlowField, Resolution};
use ndarray::Array2;
use rayon::prelude::*;

/// Nearest depth a ray can hit, metres.
const NEAR: f64 = 1e-3;
/// Which face a pixel sees: an index into the faces, or the sky.
const SKY: u32 = u32::MAX;
/// Sub-samples per axis at occlusion edges.
const SUPER: usize = 4;
/// Largest raster side of a body's texture.
const TILE: usize = 1024;

/// One rectangle of a body, in the body's frame.
#[derive(Debug, Clone)]
struct Face {
    body: usize,
    /// Face frame (x, y in the rectangle, z its normal) to body frame.
    local: Pose3,
    half: [f64; 2],
    /// Texel offset, so that a box's faces show different parts of its texture.
    offset: [f64; 2],
}

/// A face at one instant, in the camera frame.
#[derive(Debug, Clone)]
struct Placed {
    /// Face frame to camera frame.
    pose: Pose3,
    /// `n · o`: the plane is `n · X = nd`.
    nd: f64,
    half: [f64; 2],
    /// Smallest depth of its corners (0 when a corner is behind the camera): no ray hits
    /// the face nearer than this.
    near: f64,
    /// Pixel bounds of the face's image (empty when wholly behind the camera).
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

/// What the ray through one image point sees.
#[derive(Debug, Clone, Copy)]
struct Hit {
    face: u32,
    /// Camera-frame depth (z) of the hit; infinite for the sky.
    depth: f64,
    /// Face-frame coordinates of the hit.
    s: f64,
    q: f64,
}

const MISS: Hit = Hit {
    face: SKY,
    depth: f64::INFINITY,
    s: 0.0,
    q: 0.0,
};

/// A face's plane and axes along one image row, as linear functions of x: the ray's
/// `n · r`, and `a · r`, `b · r` beside `a · o`, `b · o`.
struct RowLine {
    face: u32,
    den: [f64; 2],
    s: [f64; 3],
    q: [f64; 3],
}

/// Side of the square pixel tiles that hold the faces a ray there may hit.
const TILE_PX: usize = 16;

/// The tile of `n` along one axis holding pixel coordinate `v` (pixel k spans
/// `[k - 0.5, k + 0.5)`), clamped to the image. Truncation is floor for the non-negative
/// values left after the clamp (and `floor` is a libm call on the baseline target).
#[inline]
fn tile_of(v: f64, n: usize) -> usize {
    (((v + 0.5).max(0.0) / TILE_PX as f64) as usize).min(n - 1)
}

/// `best`, or the hit on face `i` when the ray meets its plane (`den = n · r`) nearer
/// than `best` and inside the rectangle; `face_coords` gives the hit's face-frame
/// coordinates at a depth. The one acceptance rule of both ways of casting.
#[inline]
fn nearer(
    f: &Placed,
    i: u32,
    den: f64,
    best: Hit,
    face_coords: impl FnOnce(f64) -> (f64, f64),
) -> Hit {
    if den.abs() < 1e-12 {
        return best;
    }
    let depth = f.nd / den;
    if !(depth > NEAR && depth < best.depth) {
        return best;
    }
    let (s, q) = face_coords(depth);
    if s.abs() <= f.half[0] && q.abs() <= f.half[1] {
        Hit {
            face: i,
            depth,
            s,
            q,
        }
    } else {
        best
    }
}

/// Every face at one instant, with per-tile lists of the faces whose image reaches each
/// tile, nearest first.
struct Snapshot {
    placed: Vec<Placed>,
    tiles: Vec<Vec<u32>>,
    tiles_x: usize,
    tiles_y: usize,
}

impl Snapshot {
    fn new(placed: Vec<Placed>, width: usize, height: usize) -> Self {
        let (tiles_x, tiles_y) = (width.div_ceil(TILE_PX), height.div_ceil(TILE_PX));
        let mut order: Vec<u32> = (0..placed.len() as u32)
            .filter(|&i| placed[i as usize].x0 <= placed[i as usize].x1)
            .collect();
        order.sort_by(|&a, &b| placed[a as usize].near.total_cmp(&placed[b as usize].near));
        let mut tiles = vec![Vec::new(); tiles_x * tiles_y];
        let span = |lo: f64, hi: f64, n: usize| (tile_of(lo, n), tile_of(hi, n));
        for &i in &order {
            let f = &placed[i as usize];
            if f.x1 < -0.5 || f.y1 < -0.5 || f.x0 > width as f64 || f.y0 > height as f64 {
                continue;
            }
            let (tx0, tx1) = span(f.x0, f.x1, tiles_x);
            let (ty0, ty1) = span(f.y0, f.y1, tiles_y);
            for ty in ty0..=ty1 {
                for tx in tx0..=tx1 {
                    tiles[ty * tiles_x + tx].push(i);
                }
            }
        }
        Snapshot {
            placed,
            tiles,
            tiles_x,
            tiles_y,
        }
    }

    /// The faces a ray through image point `(x, y)` may hit, nearest first.
    #[inline]
    fn candidates(&self, x: f64, y: f64) -> &[u32] {
        &self.tiles[tile_of(y, self.tiles_y) * self.tiles_x + tile_of(x, self.tiles_x)]
    }
}

/// A 3-D scene with its textures rasterised and mip-mapped, ready to render.
#[derive(Debug, Clone)]
pub struct Renderer3d {
    pub scene: Scene3d,
    faces: Vec<Face>,
    /// Mip-mapped rasters, shared by bodies with the same texture and raster size.
    textures: Vec<Mip>,
    /// Each body's index into `textures`.
    texture_of: Vec<usize>,
    /// The pose of each body that never moves (no segments), computed once.
    still: Vec<Option<Pose3>>,
}

fn faces_of(solid: &Solid) -> Vec<(Pose3, [f64; 2])> {
    let frame = |a: V3, b: V3, centre: V3| Pose3 {
        r: Rot::from_columns(a, b, cross(a, b)),
        t: centre,
    };
    match *solid {
        Solid::Quad { size } => vec![(
            frame([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0; 3]),
            [size[0] / 2.0, size[1] / 2.0],
        )],
        Solid::Cuboid { size: [sx, sy, sz] } => {
            let (hx, hy, hz) = (sx / 2.0, sy / 2.0, sz / 2.0);
            vec![
                (
                    frame([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [hx, 0.0, 0.0]),
                    [hy, hz],
                ),
                (
                    frame([0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-hx, 0.0, 0.0]),
                    [hy, hz],
                ),
                (
                    frame([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, hy, 0.0]),
                    [hz, hx],
                ),
                (
                    frame([0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -hy, 0.0]),
                    [hz, hx],
                ),
                (
                    frame([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, hz]),
                    [hx, hy],
                ),
                (
                    frame([-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -hz]),
                    [hx, hy],
                ),
            ]
        }
    }
}

/// The polygon `corners` clipped to the half-space `z > NEAR` (Sutherland-Hodgman).
fn clip_near(corners: &[V3; 4]) -> Vec<V3> {
    let mut out = Vec::with_capacity(5);
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        let (ina, inb) = (a[2] > NEAR, b[2] > NEAR);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let f = (NEAR - a[2]) / (b[2] - a[2]);
            let mut p = add(a, scale(sub(b, a), f));
            p[2] = NEAR * (1.0 + 1e-9);
            out.push(p);
        }
    }
    out
}

impl Renderer3d {
    pub fn new(scene: Scene3d) -> Self {
        let mut faces = Vec::new();
        let mut textures = Vec::new();
        let mut texture_of = Vec::new();
        let mut made: Vec<(&crate::texture::Texture, usize)> = Vec::new();
        for (i, b) in scene.bodies.iter().enumerate() {
            let fs = faces_of(&b.solid);
            let extent = fs
                .iter()
                .map(|(_, h)| 2.0 * h[0].max(h[1]))
                .fold(0.0, f64::max);
            let size = ((extent / b.texel_m).ceil() as usize)
                .clamp(16, TILE)
                .next_power_of_two();
            let k = match made.iter().position(|m| *m == (&b.texture, size)) {
                Some(k) => k,
                None => {
                    let seed = scene.seed ^ (0x3D00_0000 + i as u64);
                    textures.push(Mip::new(b.texture.raster(size, seed)));
                    made.push((&b.texture, size));
                    made.len() - 1
                }
            };
            texture_of.push(k);
            for (k, (local, half)) in fs.into_iter().enumerate() {
                faces.push(Face {
                    body: i,
                    local,
                    half,
                    offset: [k as f64 * 317.0, k as f64 * 211.0],
                });
            }
        }
        let still = scene
            .bodies
            .iter()
            .map(|b| b.motion.segments.is_empty().then(|| b.motion.start()))
            .collect();
        Renderer3d {
            faces,
            textures,
            texture_of,
            still,
            scene,
        }
    }

    pub fn resolution(&self) -> Resolution {
        Resolution::new(self.scene.camera.width, self.scene.camera.height)
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.scene.camera
    }

    /// The camera's pose (camera frame to world) at `t`.
    pub fn camera_pose(&self, t: f64) -> Pose3 {
        self.scene.trajectory.pose(t)
    }

    /// Every face at `t`, ready to cast rays against.
    fn snapshot(&self, t: f64) -> Snapshot {
        let k = &self.scene.camera;
        Snapshot::new(self.placed(t), usize::from(k.width), usize::from(k.height))
    }

    /// Every face in the camera frame at `t`, in face order.
    fn placed(&self, t: f64) -> Vec<Placed> {
        let cam = self.camera_pose(t);
        let to_cam = cam.inverse();
        let bodies: Vec<Pose3> = self
            .scene
            .bodies
            .iter()
            .zip(&self.still)
            .map(|(b, still)| {
                let m = still.unwrap_or_else(|| b.motion.pose(t));
                if b.attached { m } else { to_cam.compose(&m) }
            })
            .collect();
        let k = &self.scene.camera;
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        self.faces
            .par_iter()
            .map(|f| {
                let pose = bodies[f.body].compose(&f.local);
                let (a, b, n) = (pose.r.column(0), pose.r.column(1), pose.r.column(2));
                let corners = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]].map(|[i, j]| {
                    add(
                        pose.t,
                        add(scale(a, i * f.half[0]), scale(b, j * f.half[1])),
                    )
                });
                // The part in front of the camera (clipped at z = NEAR) bounds the image.
                let front = clip_near(&corners);
                let (mut x0, mut x1, mut y0, mut y1) = (1.0, 0.0, 1.0, 0.0);
                let mut near = f64::INFINITY;
                if !front.is_empty() {
                    let ps: Vec<[f64; 2]> = front.iter().map(|c| k.project(*c)).collect();
                    let lo = |j: usize| ps.iter().map(|p| p[j]).fold(f64::INFINITY, f64::min);
                    let hi = |j: usize| ps.iter().map(|p| p[j]).fold(f64::NEG_INFINITY, f64::max);
                    (x0, x1) = ((lo(0) - 1.0).max(-1.0), (hi(0) + 1.0).min(w));
                    (y0, y1) = ((lo(1) - 1.0).max(-1.0), (hi(1) + 1.0).min(h));
                    near = front.iter().map(|c| c[2]).fold(f64::INFINITY, f64::min);
                }
                Placed {
                    nd: dot(n, pose.t),
                    pose,
                    half: f.half,
                    near,
                    x0,
                    x1,
                    y0,
                    y1,
                }
            })
            .collect()
    }

    /// The nearest face hit by the ray through image point `(x, y)`. The candidates come
    /// nearest `near` first, so the search stops at the first face that cannot be nearer
    /// than the hit already found.
    #[inline]
    fn cast(&self, snap: &Snapshot, x: f64, y: f64) -> Hit {
        let r = self.scene.camera.ray(x, y);
        let placed = &snap.placed;
        let mut best = MISS;
        for &i in snap.candidates(x, y) {
            let f = &placed[i as usize];
            if f.near >= best.depth {
                break;
            }
            if x < f.x0 || x > f.x1 || y < f.y0 || y > f.y1 {
                continue;
            }
            best = nearer(f, i, dot(f.pose.r.column(2), r), best, |depth| {
                let d = sub(scale(r, depth), f.pose.t);
                (dot(f.pose.r.column(0), d), dot(f.pose.r.column(1), d))
            });
        }
        best
    }

    /// The intensity a hit shows: its texture, filtered over the pixel's footprint (the
    /// exact derivative of the surface point with respect to the pixel coordinates).
    #[inline]
    fn shade(&self, snap: &Snapshot, hit: &Hit, x: f64, y: f64) -> f32 {
        if hit.face == SKY {
            return self.scene.sky as f32;
        }
        let k = &self.scene.camera;
        let f = &snap.placed[hit.face as usize];
        let face = &self.faces[hit.face as usize];
        let body = &self.scene.bodies[face.body];
        let n = f.pose.r.column(2);
        let r = k.ray(x, y);
        let den = dot(n, r);
        // dX/dx = depth (r' - r (n · r') / (n · r)) for r' = d r / dx.
        let along = |dr: V3| norm(sub(dr, scale(r, dot(n, dr) / den))) * hit.depth;
        let fp = along([1.0 / k.fx, 0.0, 0.0]).max(along([0.0, 1.0 / k.fy, 0.0])) / body.texel_m;
        let u = (hit.s + f.half[0]) / body.texel_m + face.offset[0];
        let v = (hit.q + f.half[1]) / body.texel_m + face.offset[1];
        self.textures[self.texture_of[face.body]].sample(u, v, fp)
    }

    /// Renders the intensity image at `t` into `out` (row-major, H x W).
    pub fn render_into(&self, t: f64, out: &mut [f32]) {
        self.render_rows(t, out, |_, _| 0.0);
    }

    /// Renders row by row and hands each finished row to `f` (as
    /// [`crate::Renderer::render_rows`]); returns the largest value `f` returned. Pixels
    /// whose 4-neighbours see another face are supersampled 4 x 4.
    pub fn render_rows<F>(&self, t: f64, out: &mut [f32], f: F) -> f32
    where
        F: Fn(usize, &mut [f32]) -> f32 + Sync,
    {
        let snap = self.snapshot(t);
        let (w, h) = (
            usize::from(self.scene.camera.width),
            usize::from(self.scene.camera.height),
        );
        let mut ids = vec![SKY; w * h];
        out.par_chunks_mut(w)
            .zip(ids.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (row, id))| self.centre_row(&snap, y, row, id));
        let ids = &ids;
        out.par_chunks_mut(w)
            .enumerate()
            .map(|(y, row)| {
                for x in 0..w {
                    let me = ids[y * w + x];
                    let edge = (x > 0 && ids[y * w + x - 1] != me)
                        || (x + 1 < w && ids[y * w + x + 1] != me)
                        || (y > 0 && ids[(y - 1) * w + x] != me)
                        || (y + 1 < h && ids[(y + 1) * w + x] != me);
                    if edge && let Some(v) = self.supersample(&snap, x as f64, y as f64, me) {
                        row[x] = v;
                    }
                }
                f(y, row)
            })
            .reduce(|| 0.0, f32::max)
    }

    /// Row `y` sampled at the pixel centres: the intensity and the face seen. As
    /// [`Self::cast`], with each candidate face's plane and axes reduced once per tile to
    /// linear functions of x along the row (the ray is `r0 + x (1 / fx, 0, 0)`).
    fn centre_row(&self, snap: &Snapshot, y: usize, row: &mut [f32], id: &mut [u32]) {
        let k = &self.scene.camera;
        let r0 = k.ray(0.0, y as f64);
        let e = [1.0 / k.fx, 0.0, 0.0];
        let mut lines = Vec::new();
        for (tx, chunk) in row.chunks_mut(TILE_PX).enumerate() {
            let x0 = tx * TILE_PX;
            let faces = snap.candidates(x0 as f64, y as f64);
            lines.clear();
            lines.extend(faces.iter().map(|&i| {
                let f = &snap.placed[i as usize];
                let (a, b, n) = (f.pose.r.column(0), f.pose.r.column(1), f.pose.r.column(2));
                RowLine {
                    face: i,
                    den: [dot(n, r0), dot(n, e)],
                    s: [dot(a, r0), dot(a, e), dot(a, f.pose.t)],
                    q: [dot(b, r0), dot(b, e), dot(b, f.pose.t)],
                }
            }));
            for (j, v) in chunk.iter_mut().enumerate() {
                let x = (x0 + j) as f64;
                let mut best = MISS;
                for l in &lines {
                    let f = &snap.placed[l.face as usize];
                    if f.near >= best.depth {
                        break;
                    }
                    if x < f.x0 || x > f.x1 {
                        continue;
                    }
                    best = nearer(f, l.face, l.den[0] + x * l.den[1], best, |depth| {
                        (
                            depth * (l.s[0] + x * l.s[1]) - l.s[2],
                            depth * (l.q[0] + x * l.q[1]) - l.q[2],
                        )
                    });
                }
                *v = self.shade(snap, &best, x, y as f64);
                id[x0 + j] = best.face;
            }
        }
    }

    /// The pixel's mean over a 4 x 4 grid of sub-samples, or `None` when the grid's four
    /// corner samples all see the face its centre sees (the boundary that flagged the
    /// pixel passes through its neighbour instead): the centre sample then stands.
    fn supersample(&self, snap: &Snapshot, x: f64, y: f64, centre: u32) -> Option<f32> {
        let at = |i: usize, j: usize| {
            let px = x + (i as f64 + 0.5) / SUPER as f64 - 0.5;
            let py = y + (j as f64 + 0.5) / SUPER as f64 - 0.5;
            (self.cast(snap, px, py), px, py)
        };
        let last = SUPER - 1;
        let corners = [(0, 0), (last, 0), (0, last), (last, last)].map(|(i, j)| at(i, j));
        if corners.iter().all(|(h, _, _)| h.face == centre) {
            return None;
        }
        let mut acc = 0f32;
        for j in 0..SUPER {
            for i in 0..SUPER {
                let k = [(0, 0), (last, 0), (0, last), (last, last)]
                    .iter()
                    .position(|&c| c == (i, j));
                let (hit, px, py) = match k {
                    Some(k) => corners[k],
                    None => at(i, j),
                };
                acc += self.shade(snap, &hit, px, py);
            }
        }
        Some(acc / (SUPER * SUPER) as f32)
    }

    /// The intensity image at `t`, shape (H, W).
    pub fn render(&self, t: f64) -> Array2<f32> {
        let (w, h) = (
            usize::from(self.scene.camera.width),
            usize::from(self.scene.camera.height),
        );
        let mut v = vec![0f32; w * h];
        self.render_into(t, &mut v);
        Array2::from_shape_vec((h, w), v).unwrap_or_else(|_| Array2::zeros((h, w)))
    }

    /// Camera-frame depth (z, metres) at each pixel centre at `t`; infinite where the
    /// pixel sees the sky.
    pub fn depth(&self, t: f64) -> Array2<f32> {
        let snap = self.snapshot(t);
        let (w, h) = (
            usize::from(self.scene.camera.width),
            usize::from(self.scene.camera.height),
        );
        let v: Vec<f32> = (0..w * h)
            .into_par_iter()
            .map(|k| self.cast(&snap, (k % w) as f64, (k / w) as f64).depth as f32)
            .collect();
        Array2::from_shape_vec((h, w), v).unwrap_or_else(|_| Array2::zeros((h, w)))
    }

    /// Ground-truth flow from `t0` to `t1`: where the 3-D point seen at each pixel centre
    /// at `t0` projects at `t1`, minus the pixel. NaN where it falls behind the camera,
    /// leaves the view or is hidden at `t1` by another face (or, for the sky, by any face).
    pub fn flow(&self, t0: f64, t1: f64) -> FlowField {
        let k = self.scene.camera;
        let (w, h) = (usize::from(k.width), usize::from(k.height));
        let (s0, s1) = (self.snapshot(t0), self.snapshot(t1));
        let (c0, c1) = (self.camera_pose(t0), self.camera_pose(t1));
        let uv: Vec<(f32, f32)> = (0..w * h)
            .into_par_iter()
            .map(|idx| {
                let (x, y) = ((idx % w) as f64, (idx / w) as f64);
                let hit = self.cast(&s0, x, y);
                let seen = if hit.face == SKY {
                    let d = c1.r.apply_t(c0.r.apply(k.ray(x, y)));
                    (d[2] > 1e-9).then_some(d)
                } else {
                    let i = hit.face as usize;
                    let local = s0.placed[i].pose.invert(scale(k.ray(x, y), hit.depth));
                    let q = s1.placed[i].pose.apply(local);
                    (q[2] > NEAR).then_some(q)
                };
                let Some(q) = seen else {
                    return (f32::NAN, f32::NAN);
                };
                let p = k.project(q);
                if !k.in_view(p) || self.cast(&s1, p[0], p[1]).face != hit.face {
                    return (f32::NAN, f32::NAN);
                }
                ((p[0] - x) as f32, (p[1] - y) as f32)
            })
            .collect();
        let to_us = |t: f64| (t * 1e6).round() as i64;
        let (u, v): (Vec<f32>, Vec<f32>) = uv.into_iter().unzip();
        FlowField {
            t0: to_us(t0),
            t1: to_us(t1),
            u: Array2::from_shape_vec((h, w), u).unwrap_or_else(|_| Array2::zeros((h, w))),
            v: Array2::from_shape_vec((h, w), v).unwrap_or_else(|_| Array2::zeros((h, w))),
        }
    }

    /// Camera-frame angular velocity (rad/s) and world-frame linear velocity (m/s) at `t`.
    pub fn camera_velocity(&self, t: f64) -> (V3, V3) {
        let tw = self.scene.trajectory.twist(t);
        let r = self.camera_pose(t).r;
        (tw.angular, r.apply(tw.velocity))
    }
}
