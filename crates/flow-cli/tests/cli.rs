//! The `spikeflow` binary end to end.
#![allow(clippy::unwrap_used)] // test helpers fail loudly

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_spikeflow"))
}

/// The output of a run that must have succeeded (its stderr in the failure message).
fn succeeded(out: std::process::Output) -> std::process::Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `spikeflow simulate` of `preset` for `duration` s at `size` (width, height) into `out`,
/// with `extra` arguments; panics with its stderr if it fails.
fn simulate(preset: &str, duration: &str, size: [&str; 2], extra: &[&str], out: &Path) {
    bin()
        .args(["simulate", "--preset", preset, "--duration", duration])
        .args(["--width", size[0], "--height", size[1]])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .map(succeeded)
        .unwrap();
}

fn shared() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if d.join("davis346-street").is_dir() {
        Some(d)
    } else {
        eprintln!("SKIPPED: real data not found at {}", d.display());
        None
    }
}

#[test]
fn info_reports_the_real_recording() {
    let Some(d) = shared() else { return };
    let out = bin()
        .arg("info")
        .arg(d.join("davis346-street"))
        .output()
        .map(succeeded)
        .unwrap();
    let s = String::from_utf8(out.stdout).unwrap();
    assert!(s.contains("resolution    346 x 260"), "{s}");
    assert!(s.contains("events        78830"), "{s}");
    assert!(s.contains("frames        59 "), "{s}");
    assert!(s.contains("IMU samples   2363"), "{s}");
    assert!(s.contains("ground truth  no"), "{s}");

    let out = bin()
        .arg("info")
        .arg(d.join("davis346-street-1200ms.aedat4"))
        .output()
        .unwrap();
    let s = String::from_utf8(out.stdout).unwrap();
    assert!(
        s.contains("AEDAT 4")
            && s.contains("events        41309")
            && s.contains("frames        31 "),
        "{s}"
    );
}

#[test]
fn info_on_a_bad_path_fails_with_a_message() {
    let out = bin()
        .args(["info", "/nonexistent/rec.aedat4"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/rec.aedat4"));
}

#[test]
fn demo_runs_and_writes_its_report_and_pictures() {
    let dir = tempfile::tempdir().unwrap();
    bin()
        .args(["demo", "--out"])
        .arg(dir.path())
        .output()
        .map(succeeded)
        .unwrap();
    let report = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for row in [
        "| zero flow |",
        "| HPF + Lucas-Kanade |",
        "| SNN (event-driven) |",
        "| converted SNN (event-driven, per-frame) |",
        "| demo, per-frame slices |",
        "spike activity",
    ] {
        assert!(report.contains(row), "report lacks {row}");
    }
    let aee = |row: &str| -> f64 {
        let line = report.lines().find(|l| l.starts_with(row)).unwrap();
        line.split('|').nth(2).unwrap().trim().parse().unwrap()
    };
    // Both shipped networks read motion on the demo's room (a seed no config uses): below
    // zero flow's AEE (0.87 x and 0.79 x when shipped; 0.41-0.48 x on the test rooms).
    let (zero, conv) = (aee("| zero flow |"), aee("| converted SNN"));
    let snn = aee("| SNN (event-driven) |");
    assert!(snn < zero, "shipped SNN {snn} against zero flow {zero}");
    assert!(conv < zero, "converted {conv} against zero flow {zero}");
    for f in [
        "events.png",
        "aps.png",
        "slice-0.png",
        "flow-predicted.png",
        "flow-converted.png",
        "flow-ground-truth.png",
        "error.png",
    ] {
        assert_eq!(image_size(&dir.path().join(f)), (128, 128), "{f}");
    }
    for f in ["default.safetensors", "converted.safetensors"] {
        assert!(dir.path().join("weights").join(f).is_file(), "{f}");
    }
}

#[test]
fn demo_formats_tour_writes_pictures() {
    let dir = tempfile::tempdir().unwrap();
    bin()
        .args(["demo", "--formats", "--out"])
        .arg(dir.path())
        .output()
        .map(succeeded)
        .unwrap();
    for f in [
        "counts.png",
        "voxel-bin2.png",
        "high-pass.png",
        "leaky.png",
        "virtual-frame.png",
        "aps-frame.png",
    ] {
        let p = dir.path().join(f);
        let (w, h) = image_size(&p);
        assert_eq!((w, h), (346, 260), "{f}");
    }
    assert!(dir.path().join("bars.aedat4").is_file());
}

/// Width and height from a PNG's IHDR chunk.
fn image_size(p: &std::path::Path) -> (u32, u32) {
    let b = std::fs::read(p).expect("reading PNG");
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn convert_rpg_to_aedat_keeps_every_event() {
    let Some(d) = shared() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("street.aedat4");
    let st = bin()
        .arg("convert")
        .arg(d.join("davis346-street"))
        .args(["--to", "aedat4"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let a = dvs_events::Recording::open(&out).unwrap();
    let r = dvs_events::Recording::open(&d.join("davis346-street")).unwrap();
    assert_eq!(a.events, r.events);
    assert_eq!(a.frames, r.frames);
    assert_eq!(a.imu, r.imu);
}

#[test]
fn infer_writes_flow_per_slice_and_eval_scores_a_suite() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let st = bin()
        .args([
            "simulate",
            "--preset",
            "indoor-flying",
            "--duration",
            "0.3",
            "--width",
            "64",
            "--height",
            "48",
            "--out",
        ])
        .arg(&rec)
        .status()
        .unwrap();
    assert!(st.success());
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    let out = dir.path().join("flow");
    bin()
        .args([
            "infer",
            "--checkpoint",
            weights,
            "--max-slices",
            "5",
            "--out",
        ])
        .arg(&out)
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    let csv = std::fs::read_to_string(out.join("slices.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6, "{csv}");
    let flow: ndarray::Array3<f32> = ndarray_npy::read_npy(out.join("flow_00000.npy")).unwrap();
    assert_eq!(flow.dim(), (2, 48, 64));
    assert_eq!(image_size(&out.join("flow_00004.png")), (64, 48));
    // With an event gate asking for more event pixels than a 3 x 3 window holds, every
    // flow is at most 9 / 1000 of the shipped one (zero where no event is near); the
    // shipped network's own gate is 1:1, and `none` keeps the flow it zeroes.
    let gated = |gate: &str| {
        let o = dir.path().join(format!("flow-{}", gate.replace(':', "-")));
        bin()
            .args(["infer", "--checkpoint", weights, "--max-slices", "2"])
            .args(["--event-gate", gate, "--out"])
            .arg(&o)
            .arg(&rec)
            .output()
            .map(succeeded)
            .unwrap();
        ndarray_npy::read_npy::<_, ndarray::Array3<f32>>(o.join("flow_00000.npy")).unwrap()
    };
    let small = gated("1:1000");
    assert!(flow.iter().any(|v| *v != 0.0));
    for (g, f) in small.iter().zip(flow.iter()) {
        assert!(g.abs() <= f.abs() * 0.009 + 1e-9, "{g} vs {f}");
    }
    assert!(small.iter().any(|v| *v != 0.0));
    assert_eq!(gated("1:1"), flow);
    let plain = gated("none");
    assert!(
        flow.iter()
            .zip(plain.iter())
            .all(|(f, p)| *f == *p || *f == 0.0)
    );
    let nonzero = |a: &ndarray::Array3<f32>| a.iter().filter(|v| **v != 0.0).count();
    assert!(nonzero(&plain) > nonzero(&flow), "the gate zeroes no flow");
    for bad in ["4", "4:0", "x:3"] {
        let o = bin()
            .args([
                "infer",
                "--checkpoint",
                weights,
                "--event-gate",
                bad,
                "--out",
            ])
            .arg(&out)
            .arg(&rec)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{bad}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("RADIUS:EVENTS"),
            "{bad}"
        );
    }
    // A bad checkpoint is an error naming it.
    let o = bin()
        .args(["infer", "--checkpoint", "/nonexistent/ckpt", "--out"])
        .arg(&out)
        .arg(&rec)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/ckpt"));
}

#[test]
fn to_spiking_writes_a_twin_as_integrate_and_fire_that_infer_runs() {
    use flow_net::train::{TrainConfig, Trainer};
    use flow_net::{Activation, Kind, NetConfig};
    let dir = tempfile::tempdir().unwrap();
    let counts = Activation::SpikeCount {
        v_th: 0.75,
        max_spikes: None,
        levels: 1,
    };
    let net = NetConfig {
        init_gain: 1.0,
        widths: [2, 2, 2, 2],
        height: 32,
        width: 32,
        ..NetConfig::small().with_twin(counts)
    };
    let twin = Trainer::new(TrainConfig::new(net)).unwrap();
    let twin_dir = dir.path().join("twin");
    twin.save(&flow_net::train::checkpoint_stem(&twin_dir))
        .unwrap();
    let stem = dir.path().join("if/checkpoint");
    let out = bin()
        .args(["to-spiking", "--checkpoint"])
        .arg(&twin_dir)
        .arg("--out")
        .arg(&stem)
        .output()
        .map(succeeded)
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("integrate-and-fire"));
    let run = Trainer::resume(&stem).unwrap();
    assert_eq!(run.net.config.kind(), Kind::Spiking);
    assert_eq!(run.net.config.spiking().unwrap().lif.tau, 1.0);
    assert!(run.net.params == twin.net.params);
    // The converted checkpoint runs event-driven inference on a recording.
    let rec = dir.path().join("rec");
    simulate("shapes", "0.2", ["32", "32"], &[], &rec);
    let flow = dir.path().join("flow");
    bin()
        .args(["infer", "--max-slices", "2", "--checkpoint"])
        .arg(dir.path().join("if"))
        .arg("--out")
        .arg(&flow)
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    assert!(flow.join("flow_00001.npy").is_file());
    // With signed neurons (and empty steps), which `infer` runs event-driven too.
    let signed = dir.path().join("signed/checkpoint");
    bin()
        .args([
            "to-spiking",
            "--signed",
            "--drain-steps",
            "3",
            "--checkpoint",
        ])
        .arg(&twin_dir)
        .arg("--out")
        .arg(&signed)
        .output()
        .map(succeeded)
        .unwrap();
    let run = Trainer::resume(&signed).unwrap();
    assert_eq!(
        run.net.config.spiking().unwrap().lif.reset,
        lif_core::Reset::Signed
    );
    assert_eq!(run.net.config.drain_steps(), 3);
    let out = bin()
        .args(["infer", "--max-slices", "2", "--checkpoint"])
        .arg(dir.path().join("signed"))
        .arg("--out")
        .arg(dir.path().join("flow-signed"))
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("EventDriven"));
    assert!(dir.path().join("flow-signed/flow_00001.npy").is_file());
    // A checkpoint that is not a spike-count twin is refused, naming it.
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    let o = bin()
        .args(["to-spiking", "--checkpoint", weights, "--out"])
        .arg(dir.path().join("no"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("weights/default") && e.contains("spike-count twin"),
        "{e}"
    );
}

#[test]
fn no_command_destroys_a_users_files_and_force_replaces_a_folder_whole() {
    let dir = tempfile::tempdir().unwrap();
    let mine = |d: &std::path::Path| {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("mine.txt"), "the user's").unwrap();
    };
    let kept = |d: &std::path::Path| {
        std::fs::read_to_string(d.join("mine.txt")).is_ok_and(|s| s == "the user's")
    };
    let refused = |cmd: &mut Command, what: &str| {
        let out = cmd.output().unwrap();
        assert!(!out.status.success(), "{what} must be refused");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let simulate = |out: &std::path::Path, force: bool| {
        let mut c = bin();
        c.args(["simulate", "--preset", "shapes", "--duration", "0.2"])
            .args(["--width", "32", "--height", "32", "--out"])
            .arg(out);
        if force {
            c.arg("--force");
        }
        c
    };
    let rec = dir.path().join("rec");
    simulate(&rec, false).output().map(succeeded).unwrap();
    let keep = dir.path().join("keep");
    mine(&keep);
    // Writing a recording into a folder that holds a user's file is refused.
    let e = refused(
        &mut simulate(&keep, false),
        "simulate into a non-empty folder",
    );
    assert!(e.contains("not empty"), "{e}");
    assert!(kept(&keep));
    let convert = |input: &std::path::Path, output: &std::path::Path, force: bool| {
        let mut c = bin();
        c.arg("convert")
            .arg(input)
            .args(["--to", "rpg"])
            .arg(output);
        if force {
            c.arg("--force");
        }
        c
    };
    refused(
        &mut convert(&rec, &keep, false),
        "convert into a non-empty folder",
    );
    assert!(kept(&keep));
    // The input itself, or a folder holding it, is refused even with --force.
    for (output, what) in [
        (rec.clone(), "onto itself"),
        (dir.path().to_path_buf(), "onto its parent"),
    ] {
        let e = refused(&mut convert(&rec, &output, true), what);
        assert!(e.contains("holds it"), "{what}: {e}");
        assert!(rec.join("events.txt").is_file(), "{what}");
    }
    // Commands that add their own files to a folder leave the user's in place.
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    bin()
        .args([
            "infer",
            "--max-slices",
            "1",
            "--checkpoint",
            weights,
            "--out",
        ])
        .arg(&keep)
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    bin()
        .args(["slice", "--method", "constant-count", "--out"])
        .arg(&keep)
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    assert!(kept(&keep) && keep.join("slices.csv").is_file());
    // --force replaces the folder whole: the new recording, nothing of the old, and no
    // temporary folder left beside it.
    simulate(&keep, true).output().map(succeeded).unwrap();
    assert!(!kept(&keep) && keep.join("events.txt").is_file());
    let stale = dvs_events::stale_temps(dir.path()).unwrap();
    let hidden: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(
        stale.is_empty() && hidden.is_empty(),
        "{stale:?} {hidden:?}"
    );
}

#[test]
fn a_3d_preset_simulates_and_info_reports_its_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("room");
    simulate("room-flying", "0.2", ["48", "36"], &[], &rec);
    let scene = std::fs::read_to_string(rec.join("scene.toml")).unwrap();
    assert!(
        scene.contains("[trajectory]") && scene.contains("fx = "),
        "{scene}"
    );
    let out = bin().arg("info").arg(&rec).output().map(succeeded).unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("resolution    48 x 36"), "{text}");
    assert!(text.contains("GT flow       5 fields"), "{text}");
    assert!(
        text.contains("frame truth   edge maps for 6 frames, depth "),
        "{text}"
    );
    // A scene TOML of the 3-D kind is taken back as one.
    let again = dir.path().join("again");
    let toml = dir.path().join("scene.toml");
    std::fs::write(&toml, &scene).unwrap();
    bin()
        .args(["simulate", "--duration", "0.1", "--scene"])
        .arg(&toml)
        .arg("--out")
        .arg(&again)
        .output()
        .map(succeeded)
        .unwrap();
    let text = std::fs::read_to_string(again.join("scene.toml")).unwrap();
    assert_eq!(
        dvs_sim::Scene3d::from_toml(&text).unwrap(),
        dvs_sim::Scene3d::from_toml(&scene).unwrap()
    );
}

#[test]
fn convert_carries_the_ground_truth_beside_a_file_output_and_keeps_a_users_own() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("shapes");
    simulate("shapes", "0.2", ["40", "30"], &[], &rec);
    let src = dvs_events::Recording::open(&rec).unwrap();
    assert!(!src.flow.is_empty());
    let outdir = dir.path().join("out");
    std::fs::create_dir_all(&outdir).unwrap();
    let convert = |to: &str, name: &str, force: bool| {
        let mut c = bin();
        c.arg("convert")
            .arg(&rec)
            .args(["--to", to])
            .arg(outdir.join(name));
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    // AEDAT 4: flow_gt.npz beside it, read back with the recording.
    assert!(convert("aedat4", "rec.aedat4", false).status.success());
    let a = dvs_events::Recording::open(&outdir.join("rec.aedat4")).unwrap();
    assert!(same_flow(&a.flow, &src.flow));
    // A second file output in that folder would overwrite that flow_gt.npz: refused
    // without --force, before anything is written, and the file is left as it was.
    let gt = outdir.join("flow_gt.npz");
    std::fs::write(&gt, b"a user's file").unwrap();
    let out = convert("npz", "rec.npz", false);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("flow_gt.npz exists"));
    assert_eq!(std::fs::read(&gt).unwrap(), b"a user's file");
    assert!(!outdir.join("rec.npz").exists());
    assert!(convert("npz", "rec.npz", true).status.success());
    let z = dvs_events::Recording::open(&outdir.join("rec.npz")).unwrap();
    assert!(same_flow(&z.flow, &src.flow));
}

/// Flow fields equal bit for bit (NaN where the GT is undefined compares equal to NaN).
fn same_flow(a: &[dvs_events::FlowField], b: &[dvs_events::FlowField]) -> bool {
    let bits = |f: &dvs_events::FlowField| -> Vec<u32> {
        f.u.iter().chain(f.v.iter()).map(|x| x.to_bits()).collect()
    };
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.t0 == y.t0 && x.t1 == y.t1 && bits(x) == bits(y))
}

#[test]
fn temps_lists_and_removes_what_a_killed_run_left_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A temporary sibling of a process that no longer runs (pid 4194305 is above Linux's
    // pid_max), one of this test's own process, and a user's file.
    std::fs::write(d.join(".events.txt.tmp-4194305-0"), b"half written").unwrap();
    let own = d.join(format!(".report.md.tmp-{}-3", std::process::id()));
    std::fs::write(&own, b"being written").unwrap();
    std::fs::write(d.join("notes.txt"), b"mine").unwrap();
    let out = bin().arg("temps").arg(d).output().map(succeeded).unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(".events.txt.tmp-4194305-0 (12 bytes)"),
        "{text}"
    );
    assert!(
        !text.contains("report.md") && !text.contains("notes.txt"),
        "{text}"
    );
    assert!(d.join(".events.txt.tmp-4194305-0").exists());
    bin()
        .arg("temps")
        .arg(d)
        .arg("--remove")
        .output()
        .map(succeeded)
        .unwrap();
    assert!(!d.join(".events.txt.tmp-4194305-0").exists());
    assert!(own.exists() && d.join("notes.txt").exists());
}

/// The real recording converted to Prophesee RAW (EVT 3.0, EVT 2.0) and DAT: `info` reads
/// its events back, `slice` cuts it and `infer` runs the shipped network on it (events
/// only: these formats hold no frames).
#[test]
fn prophesee_files_convert_and_work_with_info_slice_and_infer() {
    let Some(d) = shared() else { return };
    let dir = tempfile::tempdir().unwrap();
    let src = d.join("davis346-street-1200ms.aedat4");
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    for (to, name) in [("evt3", "r3.raw"), ("evt2", "r2.raw"), ("dat", "r.dat")] {
        let f = dir.path().join(name);
        let out = bin()
            .arg("convert")
            .arg(&src)
            .args(["--to", to])
            .arg(&f)
            .output()
            .map(succeeded)
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("shifted") && err.contains("dropped"),
            "{to}: {err}"
        );
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(said.contains("41309 events, 0 frames"), "{to}: {said}");
        let info = bin().arg("info").arg(&f).output().map(succeeded).unwrap();
        let s = String::from_utf8(info.stdout).unwrap();
        assert!(s.contains("41309") || s.contains("41,309"), "{to}: {s}");
        assert!(s.contains("346") && s.contains("260"), "{to}: {s}");
        let sl = dir.path().join(format!("slices-{to}"));
        bin()
            .args(["slice", "--method", "constant-count", "--out"])
            .arg(&sl)
            .arg(&f)
            .output()
            .map(succeeded)
            .unwrap();
        assert!(sl.join("slices.csv").is_file(), "{to}");
        let inf = bin()
            .args([
                "infer",
                "--max-slices",
                "2",
                "--checkpoint",
                weights,
                "--out",
            ])
            .arg(dir.path().join(format!("flow-{to}")))
            .arg(&f)
            .output()
            .unwrap();
        let inf = succeeded(inf);
        let said = String::from_utf8_lossy(&inf.stdout);
        assert!(
            said.contains("2 slices (constant-time 33.3 ms"),
            "{to}: {said}"
        );
        let csv = std::fs::read_to_string(dir.path().join(format!("flow-{to}/slices.csv")));
        assert_eq!(csv.unwrap().lines().count(), 3, "{to}");
    }
}

/// `infer` on events alone: the real recording as an RPG folder without images and as an
/// AEDAT 4 file without frames gives flow per slice, the index with FWL and RSAT, an
/// animated preview and a summary; both copies hold the same events, so their flows are
/// equal. With the frames, per-frame slicing cuts at the frame times.
#[test]
fn infer_runs_on_events_alone_from_an_rpg_folder_and_an_aedat_file() {
    let Some(d) = shared() else { return };
    let dir = tempfile::tempdir().unwrap();
    let rpg = dir.path().join("events-only");
    std::fs::create_dir(&rpg).unwrap();
    std::fs::copy(d.join("davis346-street/events.txt"), rpg.join("events.txt")).unwrap();
    let full = dvs_events::Recording::open(&d.join("davis346-street")).unwrap();
    let aedat = dir.path().join("events-only.aedat4");
    dvs_events::aedat::write_aedat(
        &aedat,
        full.resolution,
        dvs_events::aedat::Compression::Lz4,
        &full.events,
        &[],
        &[],
    )
    .unwrap();
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    let run = |rec: &std::path::Path, name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let o = bin()
            .args(["infer", "--checkpoint", weights, "--max-slices", "6"])
            .args(["--preview-frames", "100"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .arg(rec)
            .output()
            .map(succeeded)
            .unwrap();
        let said = String::from_utf8_lossy(&o.stdout).into_owned();
        let csv = std::fs::read_to_string(out.join("slices.csv")).unwrap();
        (
            out,
            said,
            String::from_utf8_lossy(&o.stderr).into_owned(),
            csv,
        )
    };
    let (a, said, err, csv) = run(&rpg, "rpg", &["--resolution", "346x260"]);
    assert!(err.contains("no gray frames"), "{err}");
    assert!(said.contains("6 slices (constant-time 33.3 ms"), "{said}");
    assert!(said.contains("flow warp loss"), "{said}");
    assert_eq!(csv.lines().count(), 7, "{csv}");
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let fwl: f64 = row[5].parse().unwrap();
    assert!(fwl.is_finite() && fwl > 0.0, "{row:?}");
    let gif = std::fs::read(a.join("preview.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    assert_eq!(gif.last(), Some(&0x3b), "the GIF trailer");
    let f0: ndarray::Array3<f32> = ndarray_npy::read_npy(a.join("flow_00000.npy")).unwrap();
    assert_eq!(f0.dim(), (2, 256, 344));
    assert_eq!(image_size(&a.join("flow_00005.png")), (344, 256));
    let (b, _, err, csv_b) = run(&aedat, "aedat", &[]);
    assert!(!err.contains("extent"), "AEDAT stores its size: {err}");
    assert_eq!(
        csv_b, csv,
        "the same events give the same slices and scores"
    );
    for i in 0..6 {
        let name = format!("flow_{i:05}.npy");
        let fa: ndarray::Array3<f32> = ndarray_npy::read_npy(a.join(&name)).unwrap();
        let fb: ndarray::Array3<f32> = ndarray_npy::read_npy(b.join(&name)).unwrap();
        assert_eq!(fa, fb, "{name}");
    }
    // The folder with its frames: per-frame slices between the frame times.
    let (_, said, _, csv) = run(&d.join("davis346-street"), "frames", &[]);
    assert!(said.contains("(per-frame"), "{said}");
    let times: Vec<i64> = full.frames.iter().map(|f| f.t).collect();
    for line in csv.lines().skip(1) {
        let t: Vec<i64> = line
            .split(',')
            .take(3)
            .map(|v| v.parse().unwrap())
            .collect();
        assert!(
            times.contains(&t[1]) && times.contains(&t[2]),
            "{line} {times:?}"
        );
    }
    // `eval` scores both without ground truth or frames: FWL and RSAT, the same on both.
    let o = bin()
        .args([
            "eval",
            "--checkpoint",
            weights,
            "--max-samples",
            "6",
            "--data",
        ])
        .arg(&rpg)
        .arg(&aedat)
        .output()
        .map(succeeded)
        .unwrap();
    let table = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<&str> = table
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains("events-only"))
        .collect();
    assert_eq!(rows.len(), 2, "{table}");
    let warp = |r: &str| r.split('|').nth(11).unwrap().trim().to_string();
    assert!(rows.iter().all(|r| r.contains("(no frames")), "{table}");
    assert_eq!(warp(rows[0]), warp(rows[1]));
    assert!(
        warp(rows[0]).split(" / ").all(|v| v.parse::<f64>().is_ok()),
        "{table}"
    );
    // `slice` cuts per frame as well: interior slices run from frame time to frame time.
    let sl = dir.path().join("per-frame-slices");
    bin()
        .args(["slice", "--method", "per-frame", "--out"])
        .arg(&sl)
        .arg(d.join("davis346-street"))
        .output()
        .map(succeeded)
        .unwrap();
    let csv = std::fs::read_to_string(sl.join("slices.csv")).unwrap();
    let inner: Vec<&str> = csv.lines().skip(2).collect();
    assert!(inner.len() > 20, "{csv}");
    for line in &inner[..inner.len() - 1] {
        let t0: i64 = line.split(',').nth(3).unwrap().parse().unwrap();
        assert!(times.contains(&t0), "{line}");
    }
    let o = bin()
        .args(["slice", "--method", "per-frame", "--out"])
        .arg(dir.path().join("refused-slices"))
        .arg(&rpg)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("gray frames"));
    // Per-frame slicing asked of a recording without frames is refused, naming them.
    let o = bin()
        .args(["infer", "--checkpoint", weights, "--method", "per-frame"])
        .arg("--out")
        .arg(dir.path().join("refused"))
        .arg(&aedat)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("gray frames"));
}

/// An RPG folder with events alone (no images, no calibration): `info` gives the events'
/// extent as the least sensor and says how to give the real one, which `--resolution`
/// does; a malformed size is refused.
#[test]
fn info_on_an_rpg_folder_without_images_gives_the_extent_or_the_given_size() {
    let Some(d) = shared() else { return };
    let dir = tempfile::tempdir().unwrap();
    let rpg = dir.path().join("events-only");
    std::fs::create_dir(&rpg).unwrap();
    std::fs::copy(d.join("davis346-street/events.txt"), rpg.join("events.txt")).unwrap();
    let out = bin().arg("info").arg(&rpg).output().map(succeeded).unwrap();
    let s = String::from_utf8(out.stdout).unwrap();
    assert!(
        s.contains("not stored; at least") && s.contains("--resolution"),
        "{s}"
    );
    let out = bin()
        .arg("info")
        .arg(&rpg)
        .args(["--resolution", "346x260"])
        .output()
        .map(succeeded)
        .unwrap();
    let s = String::from_utf8(out.stdout).unwrap();
    assert!(s.contains("resolution    346 x 260"), "{s}");
    let out = bin()
        .arg("info")
        .arg(&rpg)
        .args(["--resolution", "346by260"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("WxH"));
}

/// `eval` and `train` take recordings by path, in list files, under the names of a
/// datasets.toml of the user's, with the ground truth beside them or given by `--gt`;
/// a recording without frames is scored by FWL and RSAT, and training on one is refused
/// with the reason.
#[test]
fn eval_and_train_take_recording_paths_list_files_and_a_users_datasets_file() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    simulate(
        "indoor-flying",
        "0.4",
        ["80", "72"],
        &["--seed", "9401"],
        &rec,
    );
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../weights/default");
    let eval = |extra: &[&str], data: &[&std::path::Path]| {
        let o = bin()
            .args(["eval", "--checkpoint", weights, "--max-samples", "6"])
            .args(extra)
            .arg("--data")
            .args(data)
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        (
            o.status.success(),
            out,
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // The AEE column of the table's row for `label`.
    let aee = |table: &str, label: &str| -> String {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| {label} |")))
            .unwrap_or_else(|| panic!("no row {label} in {table}"));
        row.split('|').nth(5).unwrap().trim().to_string()
    };
    let (ok, table, err) = eval(&[], &[&rec]);
    assert!(ok, "{err}");
    let by_path = aee(&table, &rec.display().to_string());
    assert!(by_path.parse::<f64>().is_ok(), "{table}");
    // The same recording without its GT beside it, given by --gt.
    let bare = dir.path().join("bare");
    std::fs::create_dir(&bare).unwrap();
    std::fs::copy(rec.join("events.txt"), bare.join("events.txt")).unwrap();
    std::fs::copy(rec.join("images.txt"), bare.join("images.txt")).unwrap();
    std::fs::create_dir(bare.join("images")).unwrap();
    for e in std::fs::read_dir(rec.join("images")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), bare.join("images").join(e.file_name())).unwrap();
    }
    let (ok, table, err) = eval(&[], &[&bare]);
    assert!(ok, "{err}");
    assert_eq!(
        aee(&table, &bare.display().to_string()),
        "-",
        "no GT beside it"
    );
    let gt = rec.join("flow_gt.npz");
    let gt_arg = gt.to_str().unwrap();
    let (ok, table, err) = eval(&["--gt", gt_arg], &[&bare]);
    assert!(ok, "{err}");
    assert_eq!(aee(&table, &bare.display().to_string()), by_path);
    let (ok, _, err) = eval(&["--gt", gt_arg], &[&bare, &rec]);
    assert!(!ok && err.contains("one recording"), "{err}");
    let (ok, _, err) = eval(
        &["--gt", rec.join("events.txt").to_str().unwrap()],
        &[&bare],
    );
    assert!(!ok && err.contains("ground-truth flow file"), "{err}");
    // A list file, relative to its folder, with a comment.
    let list = dir.path().join("recordings.txt");
    std::fs::write(&list, "# mine\nrec  # simulated\n\n").unwrap();
    let (ok, table, err) = eval(&[], &[&list]);
    assert!(ok, "{err}");
    assert_eq!(
        aee(&table, &dir.path().join("rec").display().to_string()),
        by_path
    );
    std::fs::write(&list, "rec\nnot-there\n").unwrap();
    let (ok, _, err) = eval(&[], &[&list]);
    assert!(!ok && err.contains("line 2"), "{err}");
    // A user's datasets.toml: names and paths relative to it.
    let own = dir.path().join("mine.toml");
    std::fs::write(
        &own,
        "[[dataset]]\nname = \"my-room\"\nkind = \"real\"\npath = \"rec\"\n",
    )
    .unwrap();
    let (ok, table, err) = eval(
        &["--datasets", own.to_str().unwrap()],
        &[std::path::Path::new("my-room")],
    );
    assert!(ok, "{err}");
    assert_eq!(aee(&table, "my-room"), by_path);
    let (ok, _, err) = eval(&[], &[std::path::Path::new("my-room")]);
    assert!(!ok && err.contains("no dataset named `my-room`"), "{err}");
    // Events alone: FWL and RSAT only.
    let events_only = dir.path().join("events-only");
    std::fs::create_dir(&events_only).unwrap();
    std::fs::copy(rec.join("events.txt"), events_only.join("events.txt")).unwrap();
    let (ok, table, err) = eval(&[], &[&events_only]);
    assert!(ok, "{err}");
    let row = table
        .lines()
        .find(|l| l.contains("events-only"))
        .unwrap()
        .to_string();
    assert!(row.contains("(no frames"), "{row}");
    assert_eq!(
        row.split('|').nth(9).unwrap().trim(),
        "- / -",
        "no photometric error: {row}"
    );
    let fwl: f64 = row
        .split('|')
        .nth(11)
        .unwrap()
        .split('/')
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(fwl.is_finite() && fwl > 0.5, "{row}");
    // Training on paths; refused on events alone, saying why.
    let train = |data: &std::path::Path, out: &str| {
        bin()
            .args([
                "train",
                "--epochs",
                "1",
                "--batches-per-epoch",
                "1",
                "--batch",
                "2",
            ])
            .arg("--data")
            .arg(data)
            .arg("--val")
            .arg(&rec)
            .arg("--out")
            .arg(dir.path().join(out))
            .output()
            .unwrap()
    };
    succeeded(train(&list_of(&dir, &rec), "run"));
    assert!(dir.path().join("run/checkpoint.safetensors").is_file());
    let o = train(&events_only, "refused");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("photometric loss needs gray frames"), "{err}");
    // Contrast maximisation needs no frames: it trains on the events alone.
    let cfg = dir.path().join("contrast.toml");
    let shipped = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/default.toml"
    ))
    .unwrap();
    let epochs = shipped
        .lines()
        .find(|l| l.starts_with("epochs = "))
        .expect("configs/default.toml sets epochs");
    let quick = shipped
        .replace(&format!("{epochs}\n"), "epochs = 1\n")
        .replace("batches_per_epoch = 25", "batches_per_epoch = 1")
        .replace("batch = 8", "batch = 2")
        .replace(
            "lambda = 0.02",
            "lambda = 0.02\nself_supervision = \"contrast-maximisation\"",
        );
    assert!(quick.contains("contrast-maximisation") && quick.contains("epochs = 1\n"));
    std::fs::write(&cfg, quick).unwrap();
    let o = bin()
        .arg("train")
        .arg("--config")
        .arg(&cfg)
        .arg("--data")
        .arg(&events_only)
        .arg("--val")
        .arg(&rec)
        .arg("--out")
        .arg(dir.path().join("contrast"))
        .output()
        .map(succeeded)
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("contrast maximisation"));
    assert!(dir.path().join("contrast/checkpoint.safetensors").is_file());
    // A recording that joins later must be named one by one: a list file's entries carry
    // their own names, which the trainer would not know as later ones.
    let later = dir.path().join("later.toml");
    std::fs::write(
        &later,
        format!(
            "base = \"contrast.toml\"\ntrain = [{:?}]\ntrain_later = [{:?}]\ntrain_later_from = 1\nepochs = 2\n",
            events_only.display().to_string(),
            list_of(&dir, &rec).display().to_string()
        ),
    )
    .unwrap();
    let o = bin()
        .arg("train")
        .arg("--config")
        .arg(&later)
        .arg("--val")
        .arg(&rec)
        .arg("--out")
        .arg(dir.path().join("later"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("train_later entry") && err.contains("train.list"),
        "{err}"
    );
}

/// A list file naming `rec` alone, beside it.
fn list_of(dir: &tempfile::TempDir, rec: &std::path::Path) -> std::path::PathBuf {
    let p = dir.path().join("train.list");
    std::fs::write(&p, format!("{}\n", rec.display())).unwrap();
    p
}

#[test]
fn slice_by_motion_cuts_shorter_slices_when_the_scene_speeds_up() {
    // speed-change: slow for 0.4 s, then 15 times as fast for 0.2 s. At full DAVIS346
    // size: on small sensors the slow edges' events are too few to measure their speed.
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("speed");
    simulate("speed-change", "0.6", ["346", "260"], &[], &rec);
    let out = dir.path().join("slices");
    bin()
        .args([
            "slice",
            "--method",
            "motion",
            "--displacement-px",
            "2",
            "--out",
        ])
        .arg(&out)
        .arg(&rec)
        .output()
        .map(succeeded)
        .unwrap();
    let csv = std::fs::read_to_string(out.join("slices.csv")).unwrap();
    let slices: Vec<(i64, i64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<i64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[3], f[4])
        })
        .collect();
    let mean_ms = |lo: i64, hi: i64| {
        let d: Vec<f64> = slices
            .iter()
            .filter(|s| s.0 >= lo && s.1 <= hi)
            .map(|s| (s.1 - s.0) as f64 / 1000.0)
            .collect();
        assert!(!d.is_empty(), "no slice in {lo}..{hi}: {slices:?}");
        d.iter().sum::<f64>() / d.len() as f64
    };
    let (slow, fast) = (mean_ms(100_000, 400_000), mean_ms(450_000, 600_000));
    assert!(fast < 0.5 * slow, "fast {fast} ms, slow {slow} ms");
}

/// A build without the `mpi` feature started by an MPI launcher refuses to train (each
/// process would train alone into the same folder) and says how to build for MPI.
#[cfg(not(feature = "mpi"))]
#[test]
fn train_under_a_launcher_without_mpi_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let o = bin()
        .args(["train", "--epochs", "1", "--data", "x", "--out"])
        .arg(dir.path().join("run"))
        .env("OMPI_COMM_WORLD_SIZE", "2")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("one of 2 MPI processes") && err.contains("--features mpi"),
        "{err}"
    );
    assert!(!dir.path().join("run").exists(), "nothing written");
}
