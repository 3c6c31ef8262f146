//! # flow-eval
//!
//! Evaluation of optical flow exactly as the field computes it on MVSEC:
//!
//! - [`metrics`]: average end-point error (SNN paper eq. 18), %outlier (EE above 3 px and
//!   above 5 % of |GT|), the 1 / 3 / 5 px accuracies (thesis section 4.4; 3 px is
//!   EV-FlowNet's printed "%AEE"), per window and as the mean over windows;
//! - [`gt`]: ground truth for a window, EV-FlowNet's `estimate_corresponding_gt_flow` for
//!   dt = 1 and dt = 4;
//! - [`protocol`]: crop, event mask, valid GT, outdoor rows, skipped windows — every option
//!   explicit and stated in reports;
//! - [`energy`]: the SNN paper's Table 2 (activity, accumulates vs multiply-accumulates by
//!   eq. 21, energy at 0.9 / 4.6 pJ);
//! - [`warp`]: flow quality without ground truth, FWL (Stoffregen et al. 2020) and RSAT
//!   (Hagenaars et al. 2021), from the window's events warped by the flow;
//! - [`baseline`]: the classical baseline of Table 1, Lucas-Kanade between high-pass
//!   reconstructions of the events;
//! - [`colour`]: flow and error pictures; [`plot`]: line plots (training curves).

pub mod baseline;
pub mod colour;
pub mod energy;
mod error;
pub mod gt;
pub mod metrics;
pub mod plot;
pub mod protocol;
pub mod warp;

pub use error::{Error, Result};
