//! What the diagnostic examples share: failing with a message, and loading a run that
//! sees one slice per frame interval.
#![allow(dead_code, clippy::unwrap_used)]

use flow_net::data::Slicing;
use flow_net::train::{Trainer, resolve_checkpoint};

/// Prints `msg` and exits with status 2 (bad usage or input).
pub fn fail(msg: impl std::fmt::Display) -> ! {
    eprintln!("{msg}");
    std::process::exit(2)
}

/// The run at `ckpt` (a stem or a run folder), refused unless it slices per frame, the
/// one slice per frame interval that `tool` reads.
pub fn per_frame_run(tool: &str, ckpt: &str) -> Trainer {
    let run = Trainer::resume(&resolve_checkpoint(std::path::Path::new(ckpt))).unwrap();
    if run.config.data.slicing != Slicing::PerFrame {
        fail(format!(
            "{tool} reads one slice per frame interval: {ckpt} is not per-frame"
        ));
    }
    run
}

/// `net`'s forward pass on the whole frame of sample `s` of `seq` (per-frame slicing:
/// one slot, one slice), on a gradient-free tape returned beside the output.
pub fn forward_whole_frame(
    net: &flow_net::FlowNet,
    seq: &flow_net::data::Sequence,
    s: &flow_net::data::Sample,
) -> (stbp_autograd::Tape, flow_net::model::Output) {
    use flow_net::data::{BatchItem, View, batch};
    let slots = batch(&[BatchItem::new(seq, s, View::full(seq))]).slots;
    let slot = &slots[0];
    let mut tape = stbp_autograd::Tape::no_grad();
    let vars = net.params.bind(&mut tape);
    let x = net
        .input(
            &slot.spikes,
            slot.steps,
            &slot.lengths,
            seq.height,
            seq.width,
        )
        .unwrap();
    let x = tape.leaf(x, false);
    let out = net.forward(&mut tape, &vars, x, slot.steps).unwrap();
    (tape, out)
}
