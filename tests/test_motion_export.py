"""BVH and Rerun exports (issue 14 item 4). The BVH is re-parsed by a minimal reader written here
(hierarchy, channels, scipy intrinsic Euler angles, FK) and must reproduce the joints to 1e-4 m;
the .rrd is read back with rerun's own RrdReader."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imuhoi_jax.model import body
from imuhoi_jax.io import data, motion_export
from imuhoi_jax.motion import dataset

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def seq():
    return dataset.make_sequence(5, 3.0)


def _pred(seq):
    rng = np.random.default_rng(0)
    T = seq.n_frames
    return {"pose": seq.pose, "root": seq.root, "joints": seq.joints, "obj_pos": seq.obj_pos + 0.02,
            "obj_pos_fk_left": seq.obj_pos + 0.05, "obj_pos_fk_right": seq.obj_pos - 0.05, "obj_pos_imu": seq.obj_pos,
            "contact_prob": rng.random((T, 2)), "gate_weights": rng.dirichlet(np.ones(3), T), "fps": 30.0}  # fmt: skip


def parse_bvh(path):
    """-> names, parents, offsets (J, 3), channels per joint, motion (T, C), frame time."""
    toks = Path(path).read_text().split()
    names, parents, offsets, chans, stack, i = [], [], [], [], [], 0
    while toks[i] != "MOTION":
        t = toks[i]
        if t in ("ROOT", "JOINT"):
            names.append(toks[i + 1])
            parents.append(stack[-1] if stack else -1)
            i += 2
            continue
        if t == "End":  # End Site { OFFSET x y z }: 8 tokens
            i += 8
            continue
        if t == "{":
            stack.append(len(names) - 1)
        elif t == "}":
            stack.pop()
        elif t == "OFFSET":
            offsets.append([float(x) for x in toks[i + 1 : i + 4]])
            i += 4
            continue
        elif t == "CHANNELS":
            n = int(toks[i + 1])
            chans.append(toks[i + 2 : i + 2 + n])
            i += 2 + n
            continue
        i += 1
    T = int(toks[toks.index("Frames:") + 1])
    ft = float(toks[toks.index("Time:") + 1])
    vals = np.array(toks[toks.index("Time:") + 2 :], float).reshape(T, -1)
    return names, parents, np.array(offsets), chans, vals, ft


def bvh_joints(path):
    names, parents, offsets, chans, vals, ft = parse_bvh(path)
    T = vals.shape[0]
    col, G, P = 0, [None] * len(names), np.zeros((T, len(names), 3))
    for j, ch in enumerate(chans):
        v = vals[:, col : col + len(ch)]
        col += len(ch)
        pos = np.zeros((T, 3))
        rot_axes, rot_vals = "", []
        for k, c in enumerate(ch):
            if c.endswith("position"):
                pos[:, "XYZ".index(c[0])] = v[:, k]
            else:
                rot_axes += c[0]
                rot_vals.append(v[:, k])
        R = Rotation.from_euler(rot_axes, np.stack(rot_vals, 1), degrees=True).as_matrix()  # intrinsic (upper case)
        if parents[j] < 0:
            G[j], P[:, j] = R, offsets[j] + pos
        else:
            G[j] = G[parents[j]] @ R
            P[:, j] = P[:, parents[j]] + np.einsum("tij,j->ti", G[parents[j]], offsets[j])
    # BVH lists joints depth-first: back to the SMPL order by name
    idx = [names.index(n) for n in body.JOINT_NAMES]
    par = [-1 if parents[i] < 0 else body.JOINT_NAMES.index(names[parents[i]]) for i in idx]
    return sorted(names) == sorted(body.JOINT_NAMES), par, P[:, idx], ft


def test_bvh_reproduces_joints(seq, tmp_path):
    p = tmp_path / "m.bvh"
    motion_export.write_bvh(_pred(seq), p)
    same_names, parents, P, ft = bvh_joints(p)
    assert same_names and tuple(parents) == body.SMPL_PARENTS
    assert ft == pytest.approx(1 / 30, abs=1e-8)
    assert np.abs(P - seq.joints).max() < 1e-4
    # the offsets recovered from the motion are the sequence's own
    off, resid = motion_export.offsets_from_motion(seq.pose, seq.joints)
    np.testing.assert_allclose(off[1:], seq.offsets[1:], atol=1e-5)
    assert resid < 1e-5
    # Y up, metres: the head is ~1.5 m above the floor-level feet
    assert 1.0 < (P[:, 15, 1] - P[:, 10, 1]).mean() < 2.0


def test_bvh_gimbal_lock_and_errors(tmp_path):
    T = 4
    pose = np.tile(np.eye(3), (T, 24, 1, 1))
    pose[:, 18] = Rotation.from_euler("ZYX", [[0.3, 90, 0.0], [10, -90, 5], [0, 89.9999, 3], [170, 45, -170]],
                                      degrees=True).as_matrix()  # fmt: skip
    root = np.zeros((T, 3)) + [0, 0.9, 0]
    from imuhoi_jax.model.body import forward_kinematics

    _, J = forward_kinematics(body.default_offsets(), pose, root)
    motion_export.write_bvh({"pose": pose, "root": root, "joints": np.asarray(J)}, tmp_path / "g.bvh")
    assert np.abs(bvh_joints(tmp_path / "g.bvh")[2] - np.asarray(J)).max() < 1e-4
    with pytest.raises(ValueError, match="no 'pose'"):
        motion_export.write_bvh({"root": root}, tmp_path / "x.bvh")
    bad = {"pose": pose, "root": root, "joints": np.asarray(J) + np.random.default_rng(0).normal(size=(T, 24, 3))}
    with pytest.raises(ValueError, match="not FK of 'pose'"):
        motion_export.write_bvh(bad, tmp_path / "x.bvh")
    assert not (tmp_path / "x.bvh").exists()


def _rrd_columns(path):
    import rerun.chunk as rc

    cols = {}
    for ch in rc.RrdReader(str(path)).store().stream().to_chunks():
        rb = ch.to_record_batch()
        for n in rb.schema.names:
            if ":" in n or n == "frame":
                cols.setdefault((ch.entity_path, n), []).extend(rb.column(n).to_pylist())
    return cols


def test_rrd_contents(seq, tmp_path):
    pytest.importorskip("rerun")
    pred = _pred(seq)
    p = tmp_path / "r.rrd"
    motion_export.write_rrd(pred, p, seq=seq)
    cols = _rrd_columns(p)
    T = seq.n_frames
    np.testing.assert_allclose(np.ravel(cols[("/plots/contact/left", "Scalars:scalars")]), pred["contact_prob"][:, 0])
    np.testing.assert_allclose(np.ravel(cols[("/plots/gate/imu", "Scalars:scalars")]), pred["gate_weights"][:, 2])
    np.testing.assert_allclose(np.ravel(cols[("/plots/object_y/fk_left", "Scalars:scalars")]),
                               pred["obj_pos_fk_left"][:, 1], rtol=1e-6)  # fmt: skip
    np.testing.assert_allclose(np.ravel(cols[("/plots/contact/right_gt", "Scalars:scalars")]), seq.contact[:, 1])
    order = np.argsort(cols[("/world/pred/joints", "frame")])
    pos = np.array(cols[("/world/pred/joints", "Points3D:positions")])[order]
    np.testing.assert_allclose(pos, seq.joints, atol=1e-6)
    assert len(cols[("/world/gt/skeleton", "LineStrips3D:strips")]) == T
    assert len(cols[("/world/gt/skeleton", "LineStrips3D:strips")][0]) == 23  # bones
    # the box is oriented by the object IMU: its quaternion is the object's rotation
    q = np.array(cols[("/world/pred/object", "Boxes3D:quaternions")])[np.argsort(cols[("/world/pred/object", "frame")])]
    R = Rotation.from_quat(q.reshape(T, 4)).as_matrix()
    np.testing.assert_allclose(R, seq.obj_rot, atol=1e-5)


def test_cli_export(seq, tmp_path):
    np.savez(tmp_path / "pred.npz", **{k: v for k, v in _pred(seq).items()})
    data.save_sequence(seq, tmp_path / "seq.npz")
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    run = lambda *a: subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "export", *a], capture_output=True,
                                    text=True, cwd=tmp_path, env=env, timeout=300)  # fmt: skip
    r = run("--pred", "pred.npz", "--to", "m.bvh")
    assert r.returncode == 0, r.stderr
    assert np.abs(bvh_joints(tmp_path / "m.bvh")[2] - seq.joints).max() < 1e-4
    r = run("--pred", "pred.npz", "--to", "m.fbx")
    assert r.returncode == 2 and re.search(r"--to must end in \.bvh or \.rrd", r.stderr)
    r = run("--pred", "missing.npz", "--to", "m2.bvh")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "m2.bvh").exists()
    if motion_export.rerun_available():
        r = run("--pred", "pred.npz", "--input", "seq.npz", "--to", "r.rrd")
        assert r.returncode == 0, r.stderr
        assert (tmp_path / "r.rrd").stat().st_size > 1000


def test_rrd_without_rerun_is_a_clear_error(seq, tmp_path, monkeypatch):
    monkeypatch.setattr(motion_export, "rerun_available", lambda: False)
    with pytest.raises(RuntimeError, match=r"pip install 'imuhoi-jax\[rerun\]'"):
        motion_export.write_rrd(_pred(seq), tmp_path / "r.rrd")


def test_bvh_round_trip_through_the_importer(seq, tmp_path):
    """Our export -> imuhoi_jax.io.bvh (the BVH importer of issue 12, skeleton auto, rest = zero
    pose) reproduces the predicted joints within 1e-4 m."""
    from imuhoi_jax.io import bvh

    p = tmp_path / "m.bvh"
    motion_export.write_bvh(_pred(seq), p)
    out = bvh.retarget(bvh.read_bvh(p), skeleton="auto", rest=None, fps=30.0)
    assert out["info"]["skeleton"] == "smpl"
    J = out["joints"]
    shift = (J - seq.joints)[:, 0].mean(0)  # the importer puts frame 0's pelvis above the origin, feet on the floor
    assert np.abs(J - shift - seq.joints).max() < 1e-4
    assert np.abs(out["offsets"][1:] - seq.offsets[1:]).max() < 1e-4
