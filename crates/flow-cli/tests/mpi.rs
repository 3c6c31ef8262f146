//! `spikeflow train` under `mpirun` (built with the `mpi` feature): 2 ranks of 1 thread
//! give the weights of one process after 20 steps, bit for bit; a run resumes on another
//! number of ranks; a rank that dies stops the whole job; too many ranks are refused.
#![cfg(feature = "mpi")]
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_spikeflow")
}

/// `mpirun` over loopback, as root and with more ranks than cores allowed; `None`
/// (printed) where Open MPI is not installed.
fn mpirun(ranks: usize) -> Option<Command> {
    if Command::new("mpirun").arg("--version").output().is_err() {
        eprintln!("SKIPPED: mpirun not found (apt-get install libopenmpi-dev openmpi-bin)");
        return None;
    }
    let mut c = Command::new("mpirun");
    c.args([
        "--allow-run-as-root",
        "--oversubscribe",
        "--mca",
        "btl",
        "self,tcp",
    ])
    .args([
        "--mca",
        "btl_tcp_if_include",
        "lo",
        "-np",
        &ranks.to_string(),
    ])
    .arg(bin());
    Some(c)
}

fn succeeded(out: Output) -> Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Four small simulated rooms, each its own recording.
fn recordings(dir: &Path) -> Vec<PathBuf> {
    (1..=4)
        .map(|k| {
            let out = dir.join(format!("rec{k}"));
            Command::new(bin())
                .args(["simulate", "--preset", "indoor-flying", "--duration", "0.4"])
                .args([
                    "--width",
                    "80",
                    "--height",
                    "72",
                    "--seed",
                    &format!("930{k}"),
                ])
                .arg("--out")
                .arg(&out)
                .output()
                .map(succeeded)
                .unwrap();
            out
        })
        .collect()
}

/// `train` arguments: 2 shards of 2 samples, 1 thread, 10 steps per epoch.
fn train_args(c: &mut Command, recs: &[PathBuf], epochs: &str, out: &Path) {
    c.args(["train", "--shards", "2", "--batch", "4", "--threads", "1"])
        .args(["--batches-per-epoch", "10", "--epochs", epochs, "--data"])
        .args(recs)
        .arg("--val")
        .arg(&recs[0])
        .arg("--out")
        .arg(out);
}

fn weights(run: &Path) -> (Vec<u8>, Vec<u8>) {
    (
        std::fs::read(run.join("checkpoint.safetensors")).unwrap(),
        std::fs::read(run.join("checkpoint.optim.safetensors")).unwrap(),
    )
}

#[test]
fn two_ranks_train_the_weights_of_one_process_and_resume_on_one() {
    let Some(mut two) = mpirun(2) else { return };
    let dir = tempfile::tempdir().unwrap();
    let recs = recordings(dir.path());
    let alone = dir.path().join("alone");
    let mut one = Command::new(bin());
    train_args(&mut one, &recs, "2", &alone);
    succeeded(one.output().unwrap());
    let ranks = dir.path().join("ranks");
    train_args(&mut two, &recs, "2", &ranks);
    let out = succeeded(two.output().unwrap());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("in 2 shards on 2 process(es)"), "{err}");
    assert!(err.contains("gradient exchange on rank 0:"), "{err}");
    assert!(
        weights(&ranks) == weights(&alone),
        "2 ranks differ from 1 process"
    );
    // One epoch on 2 ranks, the second in one process.
    let mixed = dir.path().join("mixed");
    let mut first = mpirun(2).unwrap();
    train_args(&mut first, &recs, "1", &mixed);
    succeeded(first.output().unwrap());
    Command::new(bin())
        .args(["train", "--resume", "--epochs", "2", "--out"])
        .arg(&mixed)
        .output()
        .map(succeeded)
        .unwrap();
    assert!(
        weights(&mixed) == weights(&alone),
        "resumed on 1 process, it differs"
    );
    // Three ranks for two shards: refused on every rank, and the job ends.
    let mut three = mpirun(3).unwrap();
    train_args(&mut three, &recs, "1", &dir.path().join("three"));
    let out = three.output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("3 processes but shards = 2"), "{err}");
}

/// Kills rank 1 of a long run once it trains; `mpirun` must end with an error soon after,
/// not wait for the dead rank.
#[test]
fn a_rank_that_dies_stops_the_job_with_an_error() {
    let Some(mut job) = mpirun(2) else { return };
    let dir = tempfile::tempdir().unwrap();
    let recs = recordings(dir.path());
    let run = dir.path().join("run");
    train_args(&mut job, &recs, "1000", &run);
    let mut child = job
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let victim = loop {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "rank 1 never started"
        );
        if let Some(pid) = rank_pid(1, &run) {
            break pid;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    // Let it reach the training steps.
    std::thread::sleep(Duration::from_secs(4));
    Command::new("kill")
        .args(["-9", &victim.to_string()])
        .status()
        .unwrap();
    let killed = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if killed.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("mpirun still runs 60 s after rank 1 died");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(!status.success());
    assert!(rank_pid(0, &run).is_none(), "rank 0 outlived the job");
}

/// The process of `spikeflow train --out run` whose MPI rank is `rank` (from its
/// environment).
fn rank_pid(rank: usize, run: &Path) -> Option<u32> {
    let want = format!("OMPI_COMM_WORLD_RANK={rank}");
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let ours = cmd.starts_with(bin().as_bytes())
            && cmd
                .split(|&b| b == 0)
                .any(|a| a == run.as_os_str().as_encoded_bytes());
        if !ours {
            return None;
        }
        let env = std::fs::read(e.path().join("environ")).ok()?;
        env.split(|&b| b == 0)
            .any(|v| v == want.as_bytes())
            .then_some(pid)
    })
}
