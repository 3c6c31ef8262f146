//! The network pipeline on a file in MVSEC's exact layout (feature `hdf5`): a simulated
//! 346 x 260 recording written as `<seq>_data.hdf5` + `<seq>_gt.hdf5`, opened through the
//! MVSEC reader, cut to the protocol's central 256 x 256, evaluated with the outdoor
//! protocol (top 190 rows).
#![cfg(feature = "hdf5")]
#![allow(clippy::unwrap_used)]

use flow_net::data::{Crop, DataConfig, Sequence};
use flow_net::eval::{self, Engine};
use flow_net::{FlowNet, NetConfig};

#[test]
fn an_mvsec_layout_file_is_cropped_sliced_and_scored_by_the_protocol() {
    let sim = dvs_sim::Simulation::preset("driving", 346, 260, 4, 0.15, |_| {}).unwrap();
    let d = tempfile::tempdir().unwrap();
    let path = dvs_sim::output::write(
        &sim,
        &d.path().join("outdoor_day1"),
        dvs_sim::output::OutFormat::Mvsec,
        dvs_events::Overwrite::Refuse,
    )
    .unwrap();
    assert!(path.to_string_lossy().ends_with("_data.hdf5"));
    let rec = dvs_events::Recording::open(&path).unwrap();
    assert_eq!(rec.format, dvs_events::Format::Mvsec);
    assert!(
        !rec.flow.is_empty(),
        "the GT file beside the data file is found"
    );
    let data = DataConfig {
        crop: Some(Crop::MVSEC),
        ..DataConfig::default()
    };
    let seq = Sequence::from_recording("outdoor_day1", &rec, data).unwrap();
    assert_eq!((seq.height, seq.width), (256, 256));
    assert_eq!(seq.gt[0].u.dim(), (256, 256));
    // Events keep their place relative to the crop.
    let inside = rec
        .events
        .iter()
        .filter(|e| (2..258).contains(&(e.y as usize)) && (45..301).contains(&(e.x as usize)))
        .count();
    assert_eq!(seq.events.len(), inside);
    let protocol = eval::protocol_for("mvsec", "outdoor_day1", 1);
    assert_eq!(protocol.top_rows, Some(190));
    let net = FlowNet::new(NetConfig::small(), 1).unwrap();
    let r = eval::evaluate(
        &net,
        &seq,
        Engine::EventDriven,
        &protocol,
        Some(2),
        &flow_net::progress::Quiet,
    )
    .unwrap();
    assert!(r.zero_flow.is_some_and(|z| z.aee > 0.0));
    assert!(r.metrics.is_some());
}
