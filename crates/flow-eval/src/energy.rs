//! Energy analysis (SNN paper section 3.3.1, Table 2): spike activity, accumulates the SNN
//! actually performs, multiply-accumulates of a CNN of the same shapes (eq. 21), and the
//! energy at 0.9 pJ per accumulate and 4.6 pJ per multiply-accumulate (Horowitz 2014).

use serde::Serialize;

/// One convolution layer's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Layer {
    pub c_in: usize,
    pub c_out: usize,
    pub k_h: usize,
    pub k_w: usize,
    /// Stride (both directions); an upsampling layer before the conv has stride 1.
    pub stride: usize,
    pub h_out: usize,
    pub w_out: usize,
}

impl Layer {
    /// Eq. (21): `C_in k_w k_h C_out W H` multiply-accumulates per time step.
    pub fn macs(&self) -> u64 {
        (self.c_in * self.k_w * self.k_h * self.c_out * self.w_out * self.h_out) as u64
    }
    /// Synapses one input spike reaches: `C_out k_h k_w / stride²` on average (the
    /// border's missing taps neglected).
    pub fn fan_out(&self) -> f64 {
        (self.c_out * self.k_h * self.k_w) as f64 / (self.stride * self.stride) as f64
    }
    /// Input neurons per time step.
    pub fn inputs(&self) -> usize {
        self.c_in * self.h_out * self.stride * self.w_out * self.stride
    }
}

/// Energy per operation, pJ.
pub const E_AC_PJ: f64 = 0.9;
pub const E_MAC_PJ: f64 = 4.6;

/// The Table 2 figures for one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnergyReport {
    /// Share of neurons that fire per time step, over all layers' inputs.
    pub spike_activity: f64,
    /// Accumulates per time step of the SNN.
    pub snn_ops: f64,
    /// Multiply-accumulates per time step of the CNN of the same shapes.
    pub cnn_ops: f64,
    pub snn_energy_pj: f64,
    pub cnn_energy_pj: f64,
    /// CNN energy over SNN energy.
    pub benefit: f64,
    /// 1 - SNN energy / CNN energy.
    pub reduction: f64,
}

/// `spikes_per_step[l]`: mean spikes per time step entering layer `l` (its input).
pub fn energy(layers: &[Layer], spikes_per_step: &[f64]) -> EnergyReport {
    let cnn: f64 = layers.iter().map(|l| l.macs() as f64).sum();
    let snn: f64 = layers
        .iter()
        .zip(spikes_per_step)
        .map(|(l, s)| s * l.fan_out())
        .sum();
    let neurons: f64 = layers.iter().map(|l| l.inputs() as f64).sum();
    let spikes: f64 = spikes_per_step.iter().sum();
    let (e_snn, e_cnn) = (snn * E_AC_PJ, cnn * E_MAC_PJ);
    EnergyReport {
        spike_activity: if neurons > 0.0 { spikes / neurons } else { 0.0 },
        snn_ops: snn,
        cnn_ops: cnn,
        snn_energy_pj: e_snn,
        cnn_energy_pj: e_cnn,
        benefit: if e_snn > 0.0 {
            e_cnn / e_snn
        } else {
            f64::INFINITY
        },
        reduction: if e_cnn > 0.0 {
            1.0 - e_snn / e_cnn
        } else {
            0.0
        },
    }
}
