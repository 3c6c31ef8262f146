//! LIF parameters, the three reset forms, and surrogate gradients.
//!
//! - [`Reset::Paper`], the SNN paper's eq. (8)-(9): `u_t = u_{t-1} f(o_{t-1}) + x_t`,
//!   `f(o) = τ exp(-o / τ)`: the membrane decays by `τ` without a spike and by
//!   `τ e^{-1/τ}` after one.
//! - [`Reset::Hard`], the STBP reference code: `u_t = τ u_{t-1} (1 - o_{t-1}) + x_t`.
//! - [`Reset::Soft`]: `u_t = τ (u_{t-1} - V_th o_{t-1}) + x_t` (subtract the threshold).
//! - [`Reset::Signed`]: the soft reset, and a neuron whose net spike count so far `n_{t-1}
//!   = Σ_{s<t} o_s` is positive sends a negative spike `o_t = -1` when its membrane falls
//!   below 0 (which then gets `V_th` back): the signed neuron with memory of Wang et al.
//!   (2022). With `τ = 1` its net count over a slice is `floor(max(Σ x, 0) / V_th)`,
//!   less what one spike per step could not fire yet, whatever the order of its input:
//!   ANN-to-SNN conversion does not over-count charge that a later input takes back.
//!   With [`Lif::max_spikes`] its net count stops at a cap, as a capped spike-count twin's.
//!
//! In every form `o_t = 1[u_t > V_th]` (V_th = 0.75 in the paper), and for the signed
//! neuron also `o_t = -1` if `u_t < 0` and `n_{t-1} > 0`.
//!
//! Surrogates for `∂o/∂u` (eq. 16-17): the paper's rectangle `(1/a) 1[|u - V_th| < a/2]`
//! (STBP code: height 1, width 2·lens with lens = 0.5, i.e. `a = 1`), or a fast sigmoid
//! `1 / (1 + k |u - V_th|)²`.

use serde::{Deserialize, Serialize};

/// How the membrane is reset after a spike.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Reset {
    #[default]
    Paper,
    Hard,
    Soft,
    Signed,
}

/// Surrogate of the spike function's derivative.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Surrogate {
    /// The paper's eq. (16): `(1/a) 1[|u - V_th| < a/2]`.
    Rectangle { width: f32 },
    /// `1 / (1 + k |u - V_th|)²`.
    FastSigmoid { slope: f32 },
}

impl Default for Surrogate {
    fn default() -> Self {
        Surrogate::Rectangle { width: 1.0 }
    }
}

impl Surrogate {
    /// `∂o/∂u` at membrane `u` for threshold `v_th`.
    #[inline]
    pub fn grad(self, u: f32, v_th: f32) -> f32 {
        match self {
            Surrogate::Rectangle { width } => {
                if (u - v_th).abs() < width / 2.0 {
                    1.0 / width
                } else {
                    0.0
                }
            }
            Surrogate::FastSigmoid { slope } => {
                let d = 1.0 + slope * (u - v_th).abs();
                1.0 / (d * d)
            }
        }
    }
}

/// Neuron parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lif {
    pub v_th: f32,
    /// Decay τ (0 < τ ≤ 1 for a leak).
    pub tau: f32,
    pub reset: Reset,
    pub surrogate: Surrogate,
    /// The most net spikes a signed neuron fires over a run ([`Reset::Signed`] alone;
    /// `None`: no cap). At the cap it fires no positive spike, and its membrane keeps
    /// the charge; a later negative input still brings a negative spike. With `τ = 1`
    /// its net count is then `min(floor(max(Σ x, 0) / V_th), max_spikes)`, that of a
    /// spike-count twin with the same cap, and a cap at most the steps left after the
    /// last input leaves no charge unfired.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_spikes: Option<u32>,
}

impl Default for Lif {
    fn default() -> Self {
        Lif {
            v_th: 0.75,
            tau: 0.5,
            reset: Reset::Paper,
            surrogate: Surrogate::default(),
            max_spikes: None,
        }
    }
}

impl Lif {
    /// The factor and offset of the previous membrane: `u_t = g(o_{t-1}) u_{t-1} - h(o_{t-1}) + x_t`.
    #[inline]
    pub fn carry(&self, u_prev: f32, o_prev: f32) -> f32 {
        match self.reset {
            // o is 0 or 1: the factor is τ without a spike, τ e^{-o/τ} after one (computed
            // as one factor, so that the autograd op's precomputed τ e^{-1/τ} matches).
            Reset::Paper if o_prev == 0.0 => u_prev * self.tau,
            Reset::Paper => u_prev * (self.tau * (-o_prev / self.tau).exp()),
            Reset::Hard => self.tau * u_prev * (1.0 - o_prev),
            Reset::Soft | Reset::Signed => self.tau * (u_prev - self.v_th * o_prev),
        }
    }
    /// Whether a neuron that has fired a net `fired` spikes may fire a positive one (a
    /// signed neuron below its `max_spikes`; any other neuron always).
    #[inline]
    pub fn below_cap(&self, fired: f32) -> bool {
        match (self.reset, self.max_spikes) {
            (Reset::Signed, Some(m)) => fired < m as f32,
            _ => true,
        }
    }
    /// The spike at membrane `u` of a neuron that has fired a net `fired` spikes before
    /// (read by [`Reset::Signed`] alone).
    #[inline]
    pub fn fire(&self, u: f32, fired: f32) -> f32 {
        if u > self.v_th && self.below_cap(fired) {
            1.0
        } else if self.reset == Reset::Signed && u < 0.0 && fired > 0.0 {
            -1.0
        } else {
            0.0
        }
    }
    /// One step: new membrane and spike, for a neuron that has fired a net `fired`
    /// spikes before.
    #[inline]
    pub fn step(&self, u_prev: f32, o_prev: f32, fired: f32, x: f32) -> (f32, f32) {
        let u = self.carry(u_prev, o_prev) + x;
        (u, self.fire(u, fired))
    }

    /// Runs `n` neurons over `t` steps of input `x` (time-major, `x[s * n + i]`), from rest.
    /// Returns membranes and spikes in the same layout.
    pub fn run(&self, x: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let mut u = vec![0f32; x.len()];
        let mut o = vec![0f32; x.len()];
        if n == 0 {
            return (u, o);
        }
        let (mut up, mut op, mut fired) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        for (s, xs) in x.chunks(n).enumerate() {
            for i in 0..xs.len() {
                let (a, b) = self.step(up[i], op[i], fired[i], xs[i]);
                up[i] = a;
                op[i] = b;
                fired[i] += b;
                u[s * n + i] = a;
                o[s * n + i] = b;
            }
        }
        (u, o)
    }
}
