//! Helpers shared by the simulator's integration tests.

use ndarray::Array2;

/// Bilinear sample of `img` at (x, y), pixel centres at integers.
pub fn bilinear(img: &Array2<f32>, x: f64, y: f64) -> f32 {
    let (h, w) = img.dim();
    let (x0, y0) = (x.floor() as isize, y.floor() as isize);
    let (ax, ay) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let at = |xx: isize, yy: isize| {
        img[[
            yy.clamp(0, h as isize - 1) as usize,
            xx.clamp(0, w as isize - 1) as usize,
        ]]
    };
    let top = at(x0, y0) * (1.0 - ax) + at(x0 + 1, y0) * ax;
    let bot = at(x0, y0 + 1) * (1.0 - ax) + at(x0 + 1, y0 + 1) * ax;
    top * (1.0 - ay) + bot * ay
}
