//! Flow pictures: the Middlebury colour wheel (Baker et al. 2011; hue = direction,
//! saturation = magnitude over `max_mag`) and an end-point-error heat map.

use ndarray::Array2;

fn wheel() -> Vec<[f32; 3]> {
    let (ry, yg, gc, cb, bm, mr) = (15, 6, 4, 11, 13, 6);
    let mut w = Vec::with_capacity(55);
    let f = |i: usize, n: usize| 255.0 * i as f32 / n as f32;
    (0..ry).for_each(|i| w.push([255.0, f(i, ry), 0.0]));
    (0..yg).for_each(|i| w.push([255.0 - f(i, yg), 255.0, 0.0]));
    (0..gc).for_each(|i| w.push([0.0, 255.0, f(i, gc)]));
    (0..cb).for_each(|i| w.push([0.0, 255.0 - f(i, cb), 255.0]));
    (0..bm).for_each(|i| w.push([f(i, bm), 0.0, 255.0]));
    (0..mr).for_each(|i| w.push([255.0, 0.0, 255.0 - f(i, mr)]));
    w
}

/// RGB bytes (row-major) of a flow field; NaN pixels are black.
pub fn flow_to_rgb(u: &Array2<f32>, v: &Array2<f32>, max_mag: f32) -> Vec<u8> {
    let w = wheel();
    let n = w.len() as f32;
    let m = max_mag.max(1e-6);
    let mut out = Vec::with_capacity(u.len() * 3);
    for (&a, &b) in u.iter().zip(v.iter()) {
        if !a.is_finite() || !b.is_finite() {
            out.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let (fu, fv) = (a / m, b / m);
        let rad = (fu * fu + fv * fv).sqrt();
        let ang = (-fv).atan2(-fu) / std::f32::consts::PI;
        let fk = (ang + 1.0) / 2.0 * (n - 1.0);
        let k0 = fk.floor() as usize % w.len();
        let k1 = (k0 + 1) % w.len();
        let t = fk - fk.floor();
        for (&c0, &c1) in w[k0].iter().zip(&w[k1]) {
            let col = ((1.0 - t) * c0 + t * c1) / 255.0;
            let col = if rad <= 1.0 {
                1.0 - rad * (1.0 - col)
            } else {
                col * 0.75
            };
            out.push((255.0 * col).round().clamp(0.0, 255.0) as u8);
        }
    }
    out
}

/// Gray bytes of an end-point-error map, `max_ee` white; NaN black.
pub fn error_to_gray(ee: &Array2<f32>, max_ee: f32) -> Array2<u8> {
    ee.mapv(|e| {
        if e.is_finite() {
            (255.0 * (e / max_ee.max(1e-6)).clamp(0.0, 1.0)).round() as u8
        } else {
            0
        }
    })
}
