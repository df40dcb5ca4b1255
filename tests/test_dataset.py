"""Dataset builder (manifest, seeds, splits, reproducibility) and the resumable window sampler."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.io import data
from imuhoi_jax.motion import dataset, imu
from imuhoi_jax.motion.imu import NoiseConfig

FPS = 30.0


def _fk(offsets, pose, root):
    T = pose.shape[0]
    g = np.zeros_like(pose)
    p = np.zeros((T, 24, 3))
    g[:, 0], p[:, 0] = pose[:, 0], root
    for j in range(1, 24):
        par = body.SMPL_PARENTS[j]
        g[:, j] = g[:, par] @ pose[:, j]
        p[:, j] = p[:, par] + g[:, par] @ offsets[j]
    return g, p


def fake_motion(seed, duration_s, fps=30.0, config=None):
    """A small stand-in for synth.generate_motion with the agreed output interface."""
    rng = np.random.default_rng(seed)
    T = max(2, int(round(duration_s * fps)))
    t = np.arange(T) / fps
    offsets = body.default_offsets(rng.uniform(1.5, 1.9)).astype(np.float64)
    amp = rng.uniform(0.05, 0.3, (24, 3))
    aa = amp * np.sin(2 * np.pi * 0.5 * t[:, None, None] + rng.uniform(0, 6, (24, 3)))
    pose = Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3)
    root = offsets[0] + np.stack([0.5 * t, 0.02 * np.sin(3 * t), 0.1 * t], 1)
    g, j = _fk(offsets, pose, root)
    obj_rot = g[:, 21] @ Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    obj_pos = j[:, 21] + g[:, 21] @ np.array([0.1, 0.0, 0.05])
    f32 = lambda a: np.asarray(a, np.float32)
    return dict(pose=f32(pose), root=f32(root), joints=f32(j), global_rot=f32(g), offsets=f32(offsets),
                obj_pos=f32(obj_pos), obj_rot=f32(obj_rot), contact=np.tile([False, True], (T, 1)),
                foot_contact=np.zeros((T, 2), bool), obj_moving=np.ones(T, bool),
                object="box_small", activity="carry", subject=f"fake_{seed}")


def test_make_sequence_matches_synthesis():
    seq = dataset.make_sequence(5, 3.0, FPS, name="s", motion_fn=fake_motion)
    m = fake_motion(5, 3.0, FPS)
    ref = imu.synthesize_imus(m["global_rot"], m["joints"], m["obj_pos"], m["obj_rot"], FPS)
    for k, v in ref.items():
        assert np.array_equal(getattr(seq, k), v), k
    for k in ("pose", "root", "joints", "offsets", "obj_pos", "obj_rot", "contact", "foot_contact", "obj_moving"):
        assert np.array_equal(getattr(seq, k), m[k]), k
    assert (seq.name, seq.object, seq.activity, seq.subject, seq.fps) == ("s", "box_small", "carry", "fake_5", 30.0)
    assert seq.n_frames == 90
    noisy = dataset.make_sequence(5, 3.0, FPS, noise=NoiseConfig.default(), motion_fn=fake_motion)
    noisy2 = dataset.make_sequence(5, 3.0, FPS, noise=NoiseConfig.default(), motion_fn=fake_motion)
    assert noisy.imu_acc.tobytes() == noisy2.imu_acc.tobytes()
    assert not np.allclose(noisy.imu_acc, seq.imu_acc)
    assert np.array_equal(noisy.pose, seq.pose)  # noise touches the IMUs only


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    kw = dict(n_train=3, n_val=2, n_test=2, n_long=1, seed=7, noise=NoiseConfig.default(),
              progress=False, motion_fn=fake_motion)
    m1 = dataset.build_dataset(root / "a", **kw)
    m2 = dataset.build_dataset(root / "b", **kw)
    return root, m1, m2


def test_build_manifest_and_splits(built):
    root, m, _ = built
    d = root / "a"
    disk = data.load_manifest(d, verify_hash=True)
    assert disk["splits"] == {"train": ["train_0000", "train_0001", "train_0002"], "val": ["val_0000", "val_0001"],
                              "test": ["test_0000", "test_0001"], "long": ["long_0000"]}
    for k in ("name", "source", "created_by", "fps", "seed", "generator", "noise", "sha256"):
        assert k in disk, k
    assert disk["seed"] == 7 and disk["fps"] == 30.0
    assert disk["noise"]["train"] is None and disk["noise"]["test"] == NoiseConfig.default().to_dict()
    names = data.manifest_names(disk)
    assert len(names) == len(set(names)) == 8
    assert [p.stem for p in data.list_sequences(d)] == sorted(names)
    motion_seeds = [disk["sequences"][n]["motion_seed"] for n in names]
    assert len(set(motion_seeds)) == len(names)  # no two sequences share a motion
    for n, info in disk["sequences"].items():
        lo, hi = (60.0, 120.0) if n.startswith("long") else (5.0, 10.0)
        assert lo <= info["duration_s"] <= hi + 1 / 30, (n, info)
    test = dataset.load_split(d, "test")
    assert [s.name for s in test] == ["test_0000", "test_0001"]
    assert all(s.has_ground_truth for s in test)
    with pytest.raises(ValueError, match="no split 'bogus'"):
        dataset.load_split(d, "bogus")
    # train is clean (exact synthesis), test carries the test-time noise
    tr = dataset.load_split(d, "train")[0]
    mm = fake_motion(disk["sequences"]["train_0000"]["motion_seed"], disk["sequences"]["train_0000"]["duration_s"])
    assert np.array_equal(tr.imu_ori, np.asarray(mm["global_rot"])[:, list(body.IMU_JOINTS_ORI)])
    ts = test[0]
    ang = np.linalg.norm(Rotation.from_matrix(
        (np.swapaxes(ts.imu_ori[:, 1], -1, -2) @ _fk(ts.offsets.astype(np.float64), ts.pose.astype(np.float64),
                                                     ts.root)[0][:, 4]).reshape(-1, 3, 3)).as_rotvec(), axis=-1)
    assert ang.mean() > np.deg2rad(0.5)  # miscalibration + noise present


def test_build_is_reproducible_and_prefix_stable(built, tmp_path):
    root, m1, m2 = built
    assert m1["sha256"] == m2["sha256"]
    for n in data.manifest_names(m1):
        assert (root / "a" / f"{n}.npz").read_bytes() == (root / "b" / f"{n}.npz").read_bytes(), n
    assert (root / "a" / "manifest.json").read_bytes() == (root / "b" / "manifest.json").read_bytes()
    # fewer sequences, same seed: a prefix of the same files; another seed: other data
    m3 = dataset.build_dataset(tmp_path / "c", 1, 1, 0, 0, seed=7, noise=NoiseConfig.default(),
                               progress=False, motion_fn=fake_motion)
    for n in ("train_0000", "val_0000"):
        assert (tmp_path / "c" / f"{n}.npz").read_bytes() == (root / "a" / f"{n}.npz").read_bytes()
    m4 = dataset.build_dataset(tmp_path / "d", 1, 1, 0, 0, seed=8, noise=NoiseConfig.default(),
                               progress=False, motion_fn=fake_motion)
    assert m4["sha256"] != m3["sha256"]
    with pytest.raises(FileExistsError, match="overwrite"):
        dataset.build_dataset(tmp_path / "d", 1, 0, 0, 0, seed=8, progress=False, motion_fn=fake_motion)
    m5 = dataset.build_dataset(tmp_path / "d", 1, 0, 0, 0, seed=8, progress=False, motion_fn=fake_motion,
                               overwrite=True)
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["manifest.json", "train_0000.npz"]
    assert m5["splits"]["val"] == []


def test_build_with_the_real_generator(tmp_path):
    m = dataset.build_dataset(tmp_path, 2, 1, 1, 0, seed=0, noise=NoiseConfig.default(), progress=False)
    assert m["generator"] is not None and "synth.generate_motion" in m["source"]
    for split in ("train", "val", "test"):
        for s in dataset.load_split(tmp_path, split):
            assert s.has_ground_truth and 150 <= s.n_frames <= 301
            g, j = _fk(s.offsets.astype(np.float64), s.pose.astype(np.float64), s.root.astype(np.float64))
            np.testing.assert_allclose(s.joints, j, atol=2e-4)  # joints consistent with pose + root
            if split == "train":
                np.testing.assert_allclose(s.imu_ori, g[:, list(body.IMU_JOINTS_ORI)], atol=2e-5)


# ----------------------------------------------------------------------------------- sampler


def _seqs(lengths, fps=FPS):
    out = []
    for i, T in enumerate(lengths):
        base = dataset.make_sequence(100 + i, T / fps, fps, name=f"s{i}", motion_fn=fake_motion)
        out.append(base)
    return out


@pytest.fixture(scope="module")
def seqs():
    return _seqs([300, 200, 170, 70, 40, 260])


def _batches(sampler, n):
    return [sampler.next_batch() for _ in range(n)]


def _same(b1, b2):
    return b1.keys() == b2.keys() and all(b1[k].tobytes() == b2[k].tobytes() for k in b1)


def test_sampler_batches_match_source(seqs):
    s = dataset.WindowSampler(seqs, batch_size=3, seed=0)
    for _ in range(4):
        b = s.next_batch()
        assert b["imu_acc"].shape == (3, 120, 6, 3) and b["pose"].shape == (3, 120, 24, 3, 3)
        assert b["offsets"].shape == (3, 24, 3) and b["mask"].shape == (3, 120) and b["mask"].dtype == bool
        for r in range(3):
            sq = seqs[b["seq_index"][r]]
            n = int(b["mask"][r].sum())
            assert 60 <= n <= 120 and b["mask"][r, :n].all()
            t0 = b["start"][r]
            assert np.array_equal(b["joints"][r, :n], sq.joints[t0:t0 + n])
            assert np.array_equal(b["imu_ori"][r, n:], np.broadcast_to(sq.imu_ori[t0 + n - 1], (120 - n, 6, 3, 3)))
            assert np.array_equal(b["offsets"][r], sq.offsets)


def test_sampler_epoch_windows_cover_crops(seqs):
    s = dataset.WindowSampler(seqs, batch_size=2, seed=3)
    for epoch in range(3):
        w = s.windows(epoch)
        assert 4 not in w[:, 0]  # a 40-frame sequence is shorter than min_valid: never sampled
        short = w[w[:, 0] == 3]
        assert short.tolist() == [[3, 0, 70]]  # 70 frames: one padded window
        for i in range(len(seqs)):
            wi = w[w[:, 0] == i]
            wi = wi[np.argsort(wi[:, 1])]
            assert np.all(wi[:, 1] + wi[:, 2] <= seqs[i].n_frames)
            assert np.all(wi[1:, 1] >= wi[:-1, 1] + wi[:-1, 2])  # windows never overlap
    assert not np.array_equal(s.windows(0), s.windows(1))  # new crops and order each epoch


def test_sampler_determinism_and_exact_resume(seqs):
    a = dataset.WindowSampler(seqs, batch_size=2, seed=1)
    b = dataset.WindowSampler(seqs, batch_size=2, seed=1)
    c = dataset.WindowSampler(seqs, batch_size=2, seed=2)
    n_epoch = a.batches_per_epoch(0)
    first_a, first_b, first_c = _batches(a, 3), _batches(b, 3), _batches(c, 3)
    assert all(_same(x, y) for x, y in zip(first_a, first_b))
    assert not all(_same(x, y) for x, y in zip(first_a, first_c))
    # run past an epoch boundary, checkpoint, resume in a fresh sampler
    _batches(a, n_epoch - 2)
    state = json.loads(json.dumps(a.state_dict()))
    assert state["epoch"] == 1 and state["position"] == 1
    fresh = dataset.WindowSampler(seqs, batch_size=2, seed=1)
    fresh.load_state_dict(state)
    ahead_a, ahead_fresh = _batches(a, n_epoch + 2), _batches(fresh, n_epoch + 2)
    assert all(_same(x, y) for x, y in zip(ahead_a, ahead_fresh))
    with pytest.raises(ValueError, match="'seed'"):
        c.load_state_dict(state)


def test_sampler_rejects_bad_input(seqs):
    with pytest.raises(ValueError, match="fps"):
        dataset.WindowSampler(seqs[:1] + _seqs([200], fps=60.0), batch_size=1)
    with pytest.raises(ValueError, match="'pose'"):
        dataset.WindowSampler([seqs[0], seqs[1].replace(pose=None)], batch_size=1, keys=("imu_acc", "pose"))
    with pytest.raises(ValueError, match="batch_size"):
        dataset.WindowSampler(seqs[3:4], batch_size=5)
    s = dataset.WindowSampler([seqs[0], seqs[1].replace(pose=None)], batch_size=1)
    assert "pose" not in s.next_batch() and "imu_acc" in s.keys
