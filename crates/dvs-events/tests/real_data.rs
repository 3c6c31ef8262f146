//! Golden tests on the real DAVIS346 recording in `../shared/data` (skipped, with a
//! printed reason, when that folder is absent).
#![allow(clippy::unwrap_used)] // test helpers fail loudly

use dvs_events::aedat::{AedatReader, Packet};
use dvs_events::rpg::RpgReader;
use dvs_events::{EventSource, Resolution};
use std::path::PathBuf;

fn data_dir() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if d.join("davis346-street/events.txt").exists() {
        Some(d)
    } else {
        eprintln!("SKIPPED: real data not found at {}", d.display());
        None
    }
}

#[test]
fn rpg_and_aedat_decode_to_the_same_events() {
    let Some(d) = data_dir() else { return };
    let mut rpg = RpgReader::open(&d.join("davis346-street"), None).unwrap();
    assert_eq!(rpg.resolution(), Some(Resolution::DAVIS346));
    assert_eq!(rpg.frame_list().len(), 59);
    let all_rpg = rpg.read_all().unwrap();
    assert_eq!(all_rpg.len(), 78_830);

    let mut aedat = AedatReader::open(&d.join("davis346-street-1200ms.aedat4")).unwrap();
    assert_eq!(aedat.resolution(), Some(Resolution::DAVIS346));
    let mut frames = 0;
    let mut imu = 0;
    let mut ev = dvs_events::EventBuffer::new();
    while let Some(p) = aedat.next_packet().unwrap() {
        match p {
            Packet::Events(b) => ev.extend_from_slice(b.as_slice()),
            Packet::Frame(f) => {
                assert_eq!(f.resolution(), Resolution::DAVIS346);
                frames += 1
            }
            Packet::Imu(s) => imu += s.len(),
            _ => {}
        }
    }
    // The trim holds 41,309 events; the data README's 41,198 are those of its first
    // 1.2 s of recording time (RPG t < 1.2 s), checked below.
    assert_eq!(ev.len(), 41_309);
    assert_eq!(all_rpg.time_range(i64::MIN, 1_200_000).len(), 41_198);
    assert_eq!(frames, 31);
    assert_eq!(imu, 1_198);

    // Align origins on the first event and compare the common span event by event.
    let (a0, r0) = (ev.timestamps()[0], all_rpg.timestamps()[0]);
    let n = ev.len();
    let r = all_rpg.get_range(0..n).unwrap();
    let a = ev.as_slice();
    assert_eq!(a.x, r.x);
    assert_eq!(a.y, r.y);
    assert_eq!(a.on, r.on);
    for i in 0..n {
        assert_eq!(a.t[i] - a0, r.t[i] - r0, "event {i}");
    }
    // The RPG copy goes on past the trim.
    assert!(all_rpg.timestamps()[n] - r0 >= ev.timestamps()[n - 1] - a0);
}
