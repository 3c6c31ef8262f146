//! Spike statistics per layer and time step, as the energy analysis needs them.

use serde::Serialize;

/// Spikes of one layer, accumulated over steps and samples.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LayerStats {
    pub name: String,
    /// Neurons of the layer (per sample and step).
    pub neurons: usize,
    /// Spikes counted per time step (index = step).
    pub spikes_per_step: Vec<u64>,
    /// Samples seen per time step.
    pub samples_per_step: Vec<u64>,
}

impl LayerStats {
    pub fn new(name: &str, neurons: usize) -> Self {
        LayerStats {
            name: name.into(),
            neurons,
            ..Default::default()
        }
    }
    /// Records the spikes (values 0/1) of one sample at step `t`.
    pub fn record(&mut self, t: usize, spikes: &[f32]) {
        if self.spikes_per_step.len() <= t {
            self.spikes_per_step.resize(t + 1, 0);
            self.samples_per_step.resize(t + 1, 0);
        }
        self.spikes_per_step[t] += spikes.iter().filter(|&&s| s > 0.0).count() as u64;
        self.samples_per_step[t] += 1;
    }
    /// Share of neurons firing at step `t`.
    pub fn rate_at(&self, t: usize) -> f64 {
        match (self.spikes_per_step.get(t), self.samples_per_step.get(t)) {
            (Some(&s), Some(&n)) if n > 0 && self.neurons > 0 => {
                s as f64 / (n as f64 * self.neurons as f64)
            }
            _ => 0.0,
        }
    }
    /// Share of neurons firing per step over all steps.
    pub fn rate(&self) -> f64 {
        let s: u64 = self.spikes_per_step.iter().sum();
        let n: u64 = self.samples_per_step.iter().sum();
        if n == 0 || self.neurons == 0 {
            0.0
        } else {
            s as f64 / (n as f64 * self.neurons as f64)
        }
    }
    /// Mean spikes per sample and step.
    pub fn spikes_per_sample_step(&self) -> f64 {
        self.rate() * self.neurons as f64
    }
}
