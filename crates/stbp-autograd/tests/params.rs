//! Initialisers, Adam, and checkpoints that resume training bit for bit.
#![allow(clippy::unwrap_used)]

use stbp_autograd::{
    Adam, Conv2dSpec, Init, Params, Tape, Tensor, load_checkpoint, save_checkpoint,
};

#[test]
fn initialisers_have_their_spread_and_follow_the_seed() {
    let mut p = Params::new();
    let k = p.add("w", &[64, 32, 3, 3], Init::Kaiming, 1);
    let s = p.add("s", &[64, 32, 3, 3], Init::SpikeFlowNet, 1);
    let std = |t: &Tensor| {
        (t.data().iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / t.len() as f64).sqrt()
    };
    assert!((std(p.get(k)) / (2.0f64 / 288.0).sqrt() - 1.0).abs() < 0.03);
    assert!((std(p.get(s)) / (3.0f64 / 288.0).sqrt() - 1.0).abs() < 0.03);
    let mut q = Params::new();
    q.add("w", &[64, 32, 3, 3], Init::Kaiming, 1);
    assert_eq!(q.get(0), p.get(k));
    q.add("w2", &[64, 32, 3, 3], Init::Kaiming, 2);
    assert_ne!(q.get(1), p.get(k));
    assert_eq!(p.count(), 2 * 64 * 32 * 9);
}

#[test]
fn adam_first_step_is_lr_times_sign_and_it_converges() {
    let mut p = Params::new();
    p.insert("x", Tensor::new(&[3], vec![1.0, -2.0, 0.5]).unwrap());
    let mut opt = Adam::new(&p, 0.1);
    let loss = |p: &Params| {
        let mut t = Tape::new();
        let v = p.bind(&mut t);
        let q = t.mul(v[0], v[0]).unwrap();
        let l = t.sum(q);
        let g = t.backward(l).unwrap();
        (t.value(l).data()[0], v, g)
    };
    let (_, v, g) = loss(&p);
    opt.update(&mut p, &v, &g).unwrap();
    for (a, b) in p.get(0).data().iter().zip([0.9f32, -1.9, 0.4]) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    for _ in 0..300 {
        let (_, v, g) = loss(&p);
        opt.update(&mut p, &v, &g).unwrap();
    }
    assert!(loss(&p).0 < 1e-3, "Adam did not converge: {}", loss(&p).0);
}

/// One training step of a small conv on fixed data; returns the loss.
fn step(p: &mut Params, opt: &mut Adam) -> f32 {
    let mut t = Tape::new();
    let v = p.bind(&mut t);
    let x = t.leaf(
        Tensor::new(
            &[2, 1, 5, 5],
            (0..50).map(|i| ((i * 7) % 11) as f32 / 11.0).collect(),
        )
        .unwrap(),
        false,
    );
    let y = t.conv2d(x, v[0], Conv2dSpec { stride: 1, pad: 1 }).unwrap();
    let target = t.leaf(Tensor::full(&[2, 2, 5, 5], 0.3), false);
    let d = t.sub(y, target).unwrap();
    let q = t.mul(d, d).unwrap();
    let l = t.mean(q);
    let g = t.backward(l).unwrap();
    opt.update(p, &v, &g).unwrap();
    t.value(l).data()[0]
}

#[test]
fn checkpoints_resume_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("ckpt");
    let mut p = Params::new();
    p.add("conv.weight", &[2, 1, 3, 3], Init::Kaiming, 4);
    let mut opt = Adam::new(&p, 1e-2);
    opt.weight_decay = 1e-4;
    for _ in 0..3 {
        step(&mut p, &mut opt);
    }
    let mut cfg = toml::Table::new();
    cfg.insert("preset".into(), toml::Value::String("tiny".into()));
    save_checkpoint(&stem, &p, &opt, &cfg).unwrap();
    let straight: Vec<f32> = (0..4).map(|_| step(&mut p, &mut opt)).collect();
    let (mut p2, mut opt2, cfg2) = load_checkpoint(&stem).unwrap();
    assert_eq!(cfg2.get("preset").and_then(|v| v.as_str()), Some("tiny"));
    assert_eq!(opt2.step, 3);
    let resumed: Vec<f32> = (0..4).map(|_| step(&mut p2, &mut opt2)).collect();
    assert_eq!(
        straight.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        resumed.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(p, p2);
    assert!(
        straight[3] < straight[0],
        "training lowers the loss: {straight:?}"
    );
    // A weight that is not finite is an error naming the tensor and the element.
    p.data_mut(0)[3] = f32::NAN;
    save_checkpoint(&stem, &p, &opt, &cfg).unwrap();
    let e = load_checkpoint(&stem).unwrap_err().to_string();
    assert!(
        e.contains("conv.weight") && e.contains("element 3") && e.contains("not finite"),
        "{e}"
    );
    // A corrupt weights file is an error naming it.
    std::fs::write(dir.path().join("ckpt.safetensors"), b"garbage").unwrap();
    let e = load_checkpoint(&stem).unwrap_err().to_string();
    assert!(e.contains("ckpt.safetensors"), "{e}");
}
