"""Tests of the Python package on the real DAVIS346 recording in ../shared/data (skipped
with the reason when it is absent) and on simulated recordings: the readers, tonic's
ToFrame and ToVoxelGrid against ours, slicers, reconstructions, the simulator's ground
truth, the shipped networks against `spikeflow infer`, metrics and errors."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import spikeflow

ROOT = Path(__file__).resolve().parents[3]
DATA = Path(os.environ.get("SPIKEFLOW_SHARED_DATA", ROOT.parent / "shared" / "data"))
RPG = DATA / "davis346-street"
AEDAT = DATA / "davis346-street-1200ms.aedat4"


def need(path):
    if not path.exists():
        pytest.skip(f"{path} not found: the real recording lives in ../shared/data")
    return path


def tonic_events(ev):
    """Our events in the dtype tonic's own datasets use (int fields, p 0 / 1)."""
    out = np.empty(len(ev), dtype=[("x", int), ("y", int), ("t", int), ("p", int)])
    for k in "xyt":
        out[k] = ev[k]
    out["p"] = ev["p"].astype(int)
    return out


def test_read_gives_the_recording_with_frames_and_imu():
    rec = spikeflow.read(need(RPG))
    assert rec.size == (346, 260)
    assert rec.events.dtype == spikeflow.EVENT_DTYPE
    assert len(rec.events) == 78_830
    assert np.all(np.diff(rec.events["t"]) >= 0)
    assert rec.events["x"].max() < 346 and rec.events["y"].max() < 260
    assert rec.frames.ndim == 3 and rec.frames.shape[1:] == (260, 346)
    assert len(rec.frame_times) == len(rec.frames) >= 2
    assert rec.imu.shape == (len(rec.imu_t), 6)


def test_the_two_formats_of_the_recording_agree_and_stream_alike():
    a = spikeflow.read(need(AEDAT))
    assert len(a.events) == 41_309
    chunks = list(spikeflow.EventReader(AEDAT))
    assert sum(len(c) for c in chunks) == len(a.events)
    assert np.array_equal(np.concatenate(chunks), a.events)


def test_count_images_equal_tonic_to_frame():
    tonic = pytest.importorskip("tonic")
    rec = spikeflow.read(need(RPG))
    ev = rec.events
    tw = 10_000
    cut = spikeflow.slices(ev, rec.size, "constant-time", interval_us=tw)
    ours = spikeflow.count_images(ev, rec.size, cut)
    frames = tonic.transforms.ToFrame(
        sensor_size=(346, 260, 2), time_window=tw, include_incomplete=True
    )(tonic_events(ev))
    # The same grid from the first event: our slice starting at t0 is tonic's window k.
    k = (cut[:, 2] - ev["t"][0]) // tw
    common = k < len(frames)
    assert common.sum() >= len(frames) - 1 and common.sum() > 50
    # tonic orders the channels by polarity value (OFF, ON), ours ON, OFF.
    theirs = frames[k[common]][:, ::-1]
    assert np.array_equal(ours[common], theirs.astype(np.float32))
    as_tonic = spikeflow.count_images(ev, rec.size, cut, dtype=np.int16)
    assert as_tonic.dtype == np.int16 and np.array_equal(as_tonic[common], theirs)


def test_voxel_grids_equal_tonic_to_voxel_grid():
    tonic = pytest.importorskip("tonic")
    rec = spikeflow.read(need(RPG))
    for n in (1_000, 20_000, len(rec.events)):
        ev = rec.events[:n]
        theirs = tonic.transforms.ToVoxelGrid(sensor_size=(346, 260, 2), n_time_bins=5)(
            tonic_events(ev)
        )[:, 0]
        ours = spikeflow.voxel_grid(ev, rec.size, 5, time="tonic")
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-4)
    # Our own reading maps the last event to the last bin: every event's weight counts.
    span = spikeflow.voxel_grid(rec.events, rec.size, 5)
    net = rec.events["p"].sum() * 2 - len(rec.events)
    assert abs(span.sum() - net) < 1e-2 * len(rec.events)


def test_slicers_tile_the_stream():
    rec = spikeflow.read(need(RPG))
    for method, opts in [
        ("constant-count", {"count": 3000}),
        ("adaptive", {}),
        ("motion", {"displacement_px": 2.0}),
        ("at-times", {"times": list(rec.frame_times)}),
    ]:
        cut = spikeflow.slices(rec.events, rec.size, method, **opts)
        assert cut.dtype == np.int64 and cut.shape[1] == 4 and len(cut) > 2, method
        assert cut[0, 0] == 0 and cut[-1, 1] == len(rec.events), method
        assert np.array_equal(cut[1:, 0], cut[:-1, 1]), method
    cut = spikeflow.slices(rec.events, rec.size, "constant-count", count=3000)
    assert np.all(cut[:-1, 1] - cut[:-1, 0] == 3000)


def test_representations_and_reconstructions():
    rec = spikeflow.read(need(AEDAT))
    ev = rec.events[:5000]
    t0, t1 = int(ev["t"][0]), int(ev["t"][-1]) + 1
    ts = spikeflow.timestamp_image(ev, rec.size, t0, t1)
    assert ts.shape == (2, 260, 346) and 0 <= ts.min() and ts.max() <= 1
    st = spikeflow.spike_tensor(ev, rec.size, t0, 4, (t1 - t0) // 4 + 1)
    assert st.shape == (4, 2, 260, 346) and set(np.unique(st)) <= {0.0, 1.0}
    counts = spikeflow.spike_tensor(ev, rec.size, t0, 1, t1 - t0 + 1, count=True)
    assert counts.sum() == len(ev)
    li = spikeflow.leaky(ev, rec.size, 1.0)
    net = np.zeros((260, 346), np.float32)
    np.add.at(net, (ev["y"], ev["x"]), np.where(ev["p"], 1.0, -1.0))
    assert np.allclose(li, net)
    hp = spikeflow.high_pass(ev, rec.size, 0.0, t1)
    assert np.allclose(hp, net)
    assert np.abs(spikeflow.high_pass(ev, rec.size, 50.0, t1)).sum() < np.abs(net).sum()


def test_simulate_gives_exact_truth_that_beats_zero_flow():
    rec = spikeflow.simulate("room-flying", duration=0.5, size=(64, 64), seed=7)
    again = spikeflow.simulate("room-flying", duration=0.5, size=(64, 64), seed=7)
    assert np.array_equal(rec.events, again.events)
    assert rec.size == (64, 64) and len(rec.events) > 1000
    assert rec.flow.shape[1:] == (2, 64, 64) and len(rec.flow) == len(rec.flow_t) > 5
    truth = rec.flow[3]
    exact = spikeflow.flow_metrics(truth, truth)
    zero = spikeflow.flow_metrics(np.zeros_like(truth), truth)
    assert exact["aee"] == 0 and exact["acc1"] == 1 and zero["aee"] > 0.1
    # The pixels eval scores: event pixels (the mask), and truth that is not zero flow.
    early = rec.events[rec.events["t"] < rec.flow_t[3][1]]
    mask = spikeflow.event_pixels(early, rec.size)
    yx = set(zip(early["y"].tolist(), early["x"].tolist()))
    assert mask.shape == (64, 64) and mask.sum() == len(yx) < 64 * 64
    masked = spikeflow.flow_metrics(np.zeros_like(truth), truth, mask)
    assert masked["pixels"] <= mask.sum() and masked["pixels"] < zero["pixels"]
    assert spikeflow.flow_metrics(truth, truth, np.zeros((64, 64), bool)) is None
    assert spikeflow.flow_metrics(truth, np.zeros_like(truth)) is None
    t0, t1 = rec.flow_t[3]
    window = rec.events[(rec.events["t"] >= t0) & (rec.events["t"] < t1)]
    fwl_exact, _ = spikeflow.warp_quality(window, np.nan_to_num(truth), t0, t1)
    fwl_zero, rsat_zero = spikeflow.warp_quality(window, np.zeros_like(truth), t0, t1)
    assert abs(fwl_zero - 1) < 1e-9 and abs(rsat_zero - 1) < 1e-9
    assert fwl_exact > fwl_zero


def test_predict_equals_spikeflow_infer(tmp_path):
    rpg = need(RPG)
    out = tmp_path / "infer"
    cmd = ["cargo", "run", "--release", "-q", "-p", "flow-cli", "--", "infer",
           "--checkpoint", str(ROOT / "weights" / "default"), str(rpg), "--out", str(out),
           "--max-slices", "4", "--preview-frames", "0"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    rec = spikeflow.read(rpg)
    net = spikeflow.FlowNet.load(ROOT / "weights" / "default")
    flows = net.predict(rec.events, rec.size, frame_times=rec.frame_times)
    assert len(flows) == len(rec.frame_times) - 1
    for i in range(4):
        cli = np.load(out / f"flow_{i:05}.npy")
        assert flows[i]["flow"].shape == cli.shape
        assert np.array_equal(flows[i]["flow"], cli), i
    shipped = spikeflow.FlowNet.shipped("default")
    again = shipped.predict(rec.events[:20_000], rec.size, frame_times=rec.frame_times)
    assert np.array_equal(again[0]["flow"], flows[0]["flow"])


def test_errors_are_exceptions_with_the_core_message(tmp_path):
    with pytest.raises(FileNotFoundError):
        spikeflow.read(tmp_path / "nothing.raw")
    bad = tmp_path / "bad.raw"
    bad.write_bytes(b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n\x00\x80\x01")
    with pytest.raises(spikeflow.SpikeflowError, match="byte offset"):
        spikeflow.read(bad)
    ev = spikeflow.events_from_arrays([0, 5], [1, 400], [1, 1], [True, False])
    with pytest.raises(spikeflow.SpikeflowError, match="outside|sensor"):
        spikeflow.count_images(ev, (346, 260), [[0, 2]])
    with pytest.raises(spikeflow.SpikeflowError, match="unknown slicing method"):
        spikeflow.slices(ev, (346, 260), "sideways")
    with pytest.raises(spikeflow.SpikeflowError, match="takes no option"):
        spikeflow.slices(ev, (346, 260), "constant-time", count=3)
    with pytest.raises(spikeflow.SpikeflowError, match="no shipped network"):
        spikeflow.FlowNet.shipped("nope")
    assert issubclass(spikeflow.SpikeflowError, ValueError)
    assert "Reads a whole recording" in spikeflow.read.__doc__


def evt3_bytes(ev, size):
    """A Prophesee RAW file of EVT 3.0 words: time high when it changes, then time low, y
    and x address (with polarity) per event."""
    words, high = [], None
    for t, x, y, p in zip(ev["t"].tolist(), ev["x"].tolist(), ev["y"].tolist(), ev["p"].tolist()):
        if high != t >> 12:
            high = t >> 12
            words.append(0x8000 | high)
        words += [0x6000 | (t & 0xFFF), y, 0x2000 | (int(p) << 11) | x]
    head = f"% evt 3.0\n% format EVT3;height={size[1]};width={size[0]}\n% end\n".encode()
    return head + np.array(words, dtype="<u2").tobytes()


def test_mutated_files_raise_errors_and_never_crash(tmp_path):
    """An EVT 3.0 file written here reads back exactly; its truncations and flipped bytes,
    and an AEDAT 4 file's, either read or raise SpikeflowError, never crash, and EVT 3.0
    errors name the byte offset."""
    rng = np.random.default_rng(5)
    sim = spikeflow.simulate("room-flying", duration=0.2, size=(64, 64), seed=3)
    raw = tmp_path / "sim.raw"
    raw.write_bytes(evt3_bytes(sim.events, sim.size))
    back = spikeflow.read(raw)
    assert back.size == (64, 64) and np.array_equal(back.events, sim.events)
    sources = [raw] + ([AEDAT] if AEDAT.exists() else [])
    for src in sources:
        data = src.read_bytes()
        # The RAW file's words are mutated, its header kept (so that its errors are the
        # decoder's); the AEDAT 4 file's every byte.
        lo = data.index(b"% end\n") + 6 if src == raw else 1
        errors = 0
        for k in range(60):
            b = bytearray(data)
            if k % 2:
                b = b[: int(rng.integers(lo, len(b)))]
            else:
                for i in rng.integers(lo, len(b), 8):
                    b[i] ^= 1 << int(rng.integers(0, 8))
            p = tmp_path / f"m{k}{src.suffix}"
            p.write_bytes(bytes(b))
            try:
                spikeflow.read(p)
            except spikeflow.SpikeflowError as e:
                errors += 1
                msg = str(e)
                if src == raw:
                    assert "byte offset" in msg or ", event " in msg, msg
        assert errors > 10, src
