//! Data-parallel training: the shards of every batch computed by several ranks give the
//! same weights, bit for bit, as one process computing them all; the shards are dealt
//! deterministically; impossible layouts are refused.
#![allow(clippy::unwrap_used)]

use flow_net::data::{DataConfig, Sequence};
use flow_net::eval::protocol_for;
use flow_net::parallel::{self, Collective};
use flow_net::progress::Quiet;
use flow_net::train::{TrainConfig, Trainer};
use std::sync::{Arc, Barrier, Mutex};

mod common;
use common::*;

/// Ranks as threads of one process: each all-gather posts this rank's values, waits for
/// every rank, reads all of them, and waits again before the slots are reused.
struct ThreadRanks {
    rank: usize,
    ranks: usize,
    barrier: Arc<Barrier>,
    slots: Arc<Mutex<Vec<Vec<f64>>>>,
}

impl ThreadRanks {
    fn gather(&self, local: Vec<f64>) -> Vec<f64> {
        self.slots.lock().unwrap()[self.rank] = local;
        self.barrier.wait();
        let all = self.slots.lock().unwrap().concat();
        self.barrier.wait();
        all
    }
}

impl Collective for ThreadRanks {
    fn rank(&self) -> usize {
        self.rank
    }
    fn ranks(&self) -> usize {
        self.ranks
    }
    fn all_gather_f32(&self, local: &[f32], _: &[usize]) -> flow_net::Result<Vec<f32>> {
        let all = self.gather(local.iter().map(|&v| f64::from(v)).collect());
        Ok(all.into_iter().map(|v| v as f32).collect())
    }
    fn all_gather_f64(&self, local: &[f64], _: &[usize]) -> flow_net::Result<Vec<f64>> {
        Ok(self.gather(local.to_vec()))
    }
}

fn sequences() -> Vec<Sequence> {
    (21..25)
        .map(|seed| {
            Sequence::from_recording(
                &format!("w{seed}"),
                &recording(seed, 0.25),
                DataConfig::default(),
            )
            .unwrap()
        })
        .collect()
}

fn sharded(shards: usize) -> TrainConfig {
    TrainConfig {
        shards,
        batch: 4,
        ..train_config()
    }
}

#[test]
fn two_ranks_give_the_weights_of_one_process_bit_for_bit() {
    let seqs = sequences();
    let val = [(seqs[0].clone(), protocol_for("synthetic", "w21", 1))];
    let config = sharded(2);
    let mut alone = Trainer::new(config.clone()).unwrap();
    alone
        .train(&seqs, &val, tempfile::tempdir().unwrap().path(), &Quiet)
        .unwrap();
    let mut unsharded = Trainer::new(sharded(1)).unwrap();
    unsharded
        .train(&seqs, &val, tempfile::tempdir().unwrap().path(), &Quiet)
        .unwrap();
    assert_ne!(
        alone.net.params, unsharded.net.params,
        "the shards are part of the recipe"
    );

    let all = parallel::split(&seqs, 2, config.seed).unwrap();
    let barrier = Arc::new(Barrier::new(2));
    let slots = Arc::new(Mutex::new(vec![Vec::new(); 2]));
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let ranks: Vec<Trainer> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|rank| {
                let comm = ThreadRanks {
                    rank,
                    ranks: 2,
                    barrier: barrier.clone(),
                    slots: slots.clone(),
                };
                let mine: Vec<_> = parallel::owned(rank, 2, 2)
                    .into_iter()
                    .map(|k| all[k].clone())
                    .collect();
                let (config, val, dir) = (config.clone(), &val, dirs[rank].path());
                s.spawn(move || {
                    let mut t = Trainer::new(config).unwrap();
                    let val: &[_] = if rank == 0 { val } else { &[] };
                    t.train_shards(&mine, val, dir, &Quiet, &comm).unwrap();
                    t
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for t in &ranks {
        assert_eq!(t.net.params, alone.net.params);
        assert_eq!(t.adam, alone.adam);
        assert_eq!(t.exchange.steps, 6);
    }
    let losses = |t: &Trainer| t.log.iter().map(|l| l.train_loss).collect::<Vec<_>>();
    assert_eq!(losses(&ranks[0]), losses(&alone));
    assert_eq!(losses(&ranks[1]), losses(&alone));
    assert_eq!(ranks[0].log[1].val_loss, alone.log[1].val_loss);
    assert!(dirs[0].path().join("checkpoint.safetensors").is_file());
    assert_eq!(
        std::fs::read_dir(dirs[1].path()).unwrap().count(),
        0,
        "rank 1 writes nothing"
    );
}

#[test]
fn recordings_are_dealt_to_shards_by_the_seed_and_bad_layouts_are_refused() {
    let a = parallel::source_shards(7, 3, 5).unwrap();
    assert_eq!(a, parallel::source_shards(7, 3, 5).unwrap());
    for k in 0..3 {
        let n = a.iter().filter(|&&s| s == k).count();
        assert!((2..=3).contains(&n), "{a:?}");
    }
    assert!(
        (0..8).any(|seed| parallel::source_shards(7, 3, seed).unwrap() != a),
        "the seed deals them"
    );
    assert_eq!(parallel::source_shards(4, 1, 9).unwrap(), vec![0; 4]);
    let e = parallel::source_shards(2, 3, 1).unwrap_err().to_string();
    assert!(e.contains("shards = 3 with 2 training recordings"), "{e}");
    assert_eq!(parallel::owned(1, 2, 5), vec![1, 3]);
    let e = parallel::check_ranks(2, 3).unwrap_err().to_string();
    assert!(e.contains("3 processes but shards = 2"), "{e}");
    let e = Trainer::new(sharded(3)).unwrap_err().to_string();
    assert!(
        e.contains("shards = 3 must be at least 1 and divide batch = 4"),
        "{e}"
    );
}
