//! Concatenation along channels and nearest-neighbour x2 upsampling of `[N, C, H, W]`
//! tensors (the decoder's skip connections and resolution steps).

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn nchw(t: &Tensor, op: &'static str) -> Result<[usize; 4]> {
    match t.shape() {
        [n, c, h, w] => Ok([*n, *c, *h, *w]),
        s => Err(Error::ShapeMismatch {
            op,
            expected: "[N, C, H, W]".into(),
            got: s.to_vec(),
        }),
    }
}

impl Tape {
    /// `[N, C1, H, W]` and `[N, C2, H, W]` to `[N, C1 + C2, H, W]`.
    pub fn concat_channels(&mut self, a: Var, b: Var) -> Result<Var> {
        let ([n, c1, h, w], [n2, c2, h2, w2]) = (
            nchw(self.value(a), "concat")?,
            nchw(self.value(b), "concat")?,
        );
        if (n, h, w) != (n2, h2, w2) {
            return Err(Error::ShapeMismatch {
                op: "concat",
                expected: format!("[{n}, C, {h}, {w}]"),
                got: self.value(b).shape().to_vec(),
            });
        }
        let (pa, pb) = (c1 * h * w, c2 * h * w);
        let mut out = Vec::with_capacity(n * (pa + pb));
        for i in 0..n {
            out.extend_from_slice(&self.value(a).data()[i * pa..(i + 1) * pa]);
            out.extend_from_slice(&self.value(b).data()[i * pb..(i + 1) * pb]);
        }
        let v = Tensor::new(&[n, c1 + c2, h, w], out)?;
        Ok(self.push(v, Op::Concat { c1 }, vec![a.0, b.0]))
    }

    /// Nearest-neighbour upsampling by 2: `[N, C, H, W]` to `[N, C, 2H, 2W]`.
    pub fn upsample2(&mut self, a: Var) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "upsample2")?;
        let src = self.value(a).data();
        let mut out = vec![0f32; n * c * 4 * h * w];
        for p in 0..n * c {
            for y in 0..2 * h {
                for x in 0..2 * w {
                    out[(p * 2 * h + y) * 2 * w + x] = src[(p * h + y / 2) * w + x / 2];
                }
            }
        }
        let v = Tensor::new(&[n, c, 2 * h, 2 * w], out)?;
        Ok(self.push(v, Op::Upsample2, vec![a.0]))
    }
}

pub(super) fn backward(op: &Op, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    match op {
        Op::Concat { c1 } => {
            let [n, c, h, w] = nchw(g, "concat")?;
            let (pa, pb) = (c1 * h * w, (c - c1) * h * w);
            let (mut ga, mut gb) = (Vec::with_capacity(n * pa), Vec::with_capacity(n * pb));
            for i in 0..n {
                let s = &g.data()[i * (pa + pb)..(i + 1) * (pa + pb)];
                ga.extend_from_slice(&s[..pa]);
                gb.extend_from_slice(&s[pa..]);
            }
            Ok(vec![
                Some(Tensor::new(p[0].shape(), ga)?),
                Some(Tensor::new(p[1].shape(), gb)?),
            ])
        }
        _ => {
            let [n, c, h, w] = nchw(p[0], "upsample2")?;
            let mut ga = vec![0f32; n * c * h * w];
            for q in 0..n * c {
                for y in 0..2 * h {
                    for x in 0..2 * w {
                        ga[(q * h + y / 2) * w + x / 2] += g.data()[(q * 2 * h + y) * 2 * w + x];
                    }
                }
            }
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
    }
}
