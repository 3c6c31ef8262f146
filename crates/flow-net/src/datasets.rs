//! `datasets.toml` ([`flow_datasets`], re-exported here) and cutting an opened dataset
//! into a [`crate::data::Sequence`] with its evaluation protocol.

pub use flow_datasets::*;

use std::path::Path;

/// Opens dataset `name` and cuts it into a [`crate::data::Sequence`] with `data`'s
/// slicing; MVSEC sequences get the protocol's central 256 x 256 crop. Returns the
/// sequence and its evaluation protocol.
pub fn sequence(
    m: &Manifest,
    name: &str,
    dir: &Path,
    data: crate::data::DataConfig,
) -> crate::Result<(crate::data::Sequence, flow_eval::protocol::EvalConfig)> {
    sequence_seen(m, name, dir, data, false)
}

/// [`sequence`], or with `mirrored` the dataset seen in a mirror
/// ([`dvs_events::Recording::mirrored`]: left and right swapped, the horizontal flow negated), named
/// `NAME (mirrored)`: a check that a network reads motion from the events rather than
/// predicting its training worlds' prevailing motion, which scores well on a suite that
/// moves mostly one way and badly on its mirror image.
pub fn sequence_seen(
    m: &Manifest,
    name: &str,
    dir: &Path,
    data: crate::data::DataConfig,
    mirrored: bool,
) -> crate::Result<(crate::data::Sequence, flow_eval::protocol::EvalConfig)> {
    let src = Source::Named(name.to_string());
    let opened = open_source(m, &src, dir, None)?;
    cut(&opened, data, mirrored)
}

/// Cuts an opened source into a [`crate::data::Sequence`] with `data`'s slicing (MVSEC
/// gets the protocol's central 256 x 256 crop), with its evaluation protocol; with
/// `mirrored` the recording is seen in a mirror first (see [`sequence_seen`]).
pub fn cut(
    o: &Opened,
    mut data: crate::data::DataConfig,
    mirrored: bool,
) -> crate::Result<(crate::data::Sequence, flow_eval::protocol::EvalConfig)> {
    if o.kind == "mvsec" && data.crop.is_none() {
        data.crop = Some(crate::data::Crop::MVSEC);
    }
    let mut label = o.label.clone();
    let mirror;
    let rec = if mirrored {
        mirror = o.recording.mirrored()?;
        label.push_str(" (mirrored)");
        &mirror
    } else {
        &o.recording
    };
    let seq = crate::data::Sequence::from_recording(&label, rec, data)?;
    // MVSEC's protocol tells outdoor sequences by name; a path gives its file's.
    let name = match o.recording.format {
        dvs_events::Format::Mvsec => o
            .recording
            .path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        _ => o.label.clone(),
    };
    Ok((
        seq,
        crate::eval::protocol_for(&o.kind, &name, data.dt_frames),
    ))
}
