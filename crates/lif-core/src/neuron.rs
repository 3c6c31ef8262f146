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
//! - [`Reset::Ternary`] (ours, after the ternary spikes of Guo et al., AAAI 2024): the soft
//!   reset, and a neuron sends `o_t = -1` when its membrane falls below `-V_th` (which then
//!   gets `V_th` back), whatever it fired before: a membrane's sign reaches the next layer,
//!   each spike of either sign one accumulate there.
//!
//! In every form `o_t = 1[u_t > V_th]` (V_th = 0.75 in the paper), for the signed
//! neuron also `o_t = -1` if `u_t < 0` and `n_{t-1} > 0`, and for the ternary one
//! `o_t = -1` if `u_t < -V_th`.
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
    Ternary,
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

/// One reset form's carry of the previous step into the membrane, `u_t = g(u_{t-1},
/// o_{t-1}) + x_t`, with its partial derivatives for STBP's backward pass (eq. 14-15):
/// written once here and monomorphised by lif-core's neurons and event-driven layers and
/// by stbp-autograd's fused op, so that the three run the same recurrence bit for bit.
pub trait Carry: Copy + Send + Sync {
    /// `g(u, o)` for the previous membrane `u` and spike `o`.
    fn carry(self, u: f32, o: f32) -> f32;
    /// `(∂g/∂u, ∂g/∂o)` at `(u, o)`.
    fn partials(self, u: f32, o: f32) -> (f32, f32);
}

/// [`Reset::Paper`]: `g = u τ e^{-o/τ}`. Spikes are 0 or 1, so the factor takes one of
/// two precomputed values.
#[derive(Debug, Clone, Copy)]
pub struct PaperCarry {
    tau: f32,
    /// `τ e^{-1/τ}`, the factor after a spike.
    after_spike: f32,
    /// `e^{-1/τ}`.
    decay: f32,
}

impl PaperCarry {
    pub fn new(tau: f32) -> Self {
        let decay = (-1.0 / tau).exp();
        PaperCarry {
            tau,
            after_spike: tau * decay,
            decay,
        }
    }
}

impl Carry for PaperCarry {
    #[inline]
    fn carry(self, u: f32, o: f32) -> f32 {
        u * if o == 0.0 { self.tau } else { self.after_spike }
    }
    #[inline]
    fn partials(self, u: f32, o: f32) -> (f32, f32) {
        if o == 0.0 {
            (self.tau, -u)
        } else {
            (self.after_spike, -u * self.decay)
        }
    }
}

/// [`Reset::Hard`]: `g = τ u (1 - o)`.
#[derive(Debug, Clone, Copy)]
pub struct HardCarry {
    pub tau: f32,
}

impl Carry for HardCarry {
    #[inline]
    fn carry(self, u: f32, o: f32) -> f32 {
        self.tau * u * (1.0 - o)
    }
    #[inline]
    fn partials(self, u: f32, o: f32) -> (f32, f32) {
        (self.tau * (1.0 - o), -self.tau * u)
    }
}

/// [`Reset::Soft`], [`Reset::Signed`] and [`Reset::Ternary`]: `g = τ (u - V_th o)`.
#[derive(Debug, Clone, Copy)]
pub struct SoftCarry {
    pub tau: f32,
    pub v_th: f32,
}

impl Carry for SoftCarry {
    #[inline]
    fn carry(self, u: f32, o: f32) -> f32 {
        self.tau * (u - self.v_th * o)
    }
    #[inline]
    fn partials(self, _u: f32, _o: f32) -> (f32, f32) {
        (self.tau, -self.tau * self.v_th)
    }
}

impl Lif {
    /// `g(u_{t-1}, o_{t-1})` of this neuron's reset form ([`Carry`]): `u_t = g + x_t`.
    #[inline]
    pub fn carry(&self, u_prev: f32, o_prev: f32) -> f32 {
        match self.reset {
            Reset::Paper => PaperCarry::new(self.tau).carry(u_prev, o_prev),
            Reset::Hard => HardCarry { tau: self.tau }.carry(u_prev, o_prev),
            Reset::Soft | Reset::Signed | Reset::Ternary => self.soft_carry().carry(u_prev, o_prev),
        }
    }
    /// The soft reset's carry with this neuron's decay and threshold.
    pub fn soft_carry(&self) -> SoftCarry {
        SoftCarry {
            tau: self.tau,
            v_th: self.v_th,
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
        } else if (self.reset == Reset::Signed && u < 0.0 && fired > 0.0)
            || (self.reset == Reset::Ternary && u < -self.v_th)
        {
            -1.0
        } else {
            0.0
        }
    }
    /// Whether these neurons also fire `-1` spikes (signed and ternary neurons).
    pub fn fires_negative(&self) -> bool {
        matches!(self.reset, Reset::Signed | Reset::Ternary)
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
