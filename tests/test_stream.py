"""Live stream (issue 14 item 3): datagram layouts, the frame sequencer, and a recorded sequence
sent over loopback UDP giving the outputs of `imuhoi infer --stream` (the reference), also with
reordered, repeated, dropped and malformed datagrams (reference: infer --stream --on-invalid hold
on the sequence with the dropped frame set to NaN). Loopback only; every loop is bounded."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imuhoi_jax import cli
from imuhoi_jax.io import data, stream
from imuhoi_jax.motion import dataset
from imuhoi_jax.model import pipeline as model
from tests.test_sensors import TINY


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    seq = dataset.make_sequence(2, 2.0)
    data.save_sequence(seq, d / "seq.npz")
    (d / "tiny.json").write_text(json.dumps(TINY))
    cfg = model.ModelConfig.from_dict(TINY)
    params = model.init_params(jax.random.PRNGKey(0), cfg)
    return d, seq, params, cfg


def _infer_stream(d, inp, out, *extra):
    args = cli.build_parser().parse_args(["infer", "--config", str(d / "tiny.json"), "--input", str(inp), "--out",
                                          str(out), "--stream", "--calibrated-init", "--obj-pos", "0.3", "0", "0.5",
                                          *extra])  # fmt: skip
    from imuhoi_jax.commands import infer

    assert infer.main(args) == 0
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def _serve(params, cfg, send, window=3):
    """Run a StreamServer on a free loopback port in a thread, call send(address), collect the
    JSON lines it sends to a loopback UDP sink. -> (records, summary)."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(5.0)
    srv_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv_sock.bind(("127.0.0.1", 0))
    runner = stream.StreamRunner(params, cfg, obj_pos=[0.3, 0.0, 0.5])
    server = stream.StreamServer(runner, None, f"udp://127.0.0.1:{sink.getsockname()[1]}", window=window,
                                 max_wait_s=5.0, idle_timeout_s=20.0, max_frames=1000, log=None, sock=srv_sock)  # fmt: skip
    result, recs = {}, []

    def read():  # concurrently: a UDP socket buffer holds only ~30 of these ~6 KB lines
        sink.settimeout(0.5)
        for _ in range(100000):
            try:
                recs.append(json.loads(sink.recv(1 << 20)))
            except socket.timeout:
                if "summary" in result:
                    break

    th = threading.Thread(target=lambda: result.setdefault("summary", server.serve()), daemon=True)
    rd = threading.Thread(target=read, daemon=True)
    rd.start()
    th.start()
    send(srv_sock.getsockname())
    th.join(timeout=120)
    rd.join(timeout=10)
    assert not th.is_alive() and not rd.is_alive(), "the server did not stop"
    sink.close()
    return recs, result["summary"]


def _compare(recs, ref, frames):
    for r, t in zip(recs, frames):
        assert r["frame"] == t
        for k in ("pose", "root", "joints", "obj_pos", "obj_pos_imu", "contact_prob", "gate_weights"):
            np.testing.assert_allclose(np.asarray(r[k]), ref[k][t], atol=2e-5, err_msg=f"frame {t} key {k}")


@pytest.fixture(scope="module")
def ref(setup):
    d = setup[0]
    return _infer_stream(d, d / "seq.npz", d / "ref.npz")


def test_loopback_equals_infer_stream(setup, ref):
    d, seq, params, cfg = setup
    T = seq.n_frames
    recs, summary = _serve(params, cfg, lambda a: stream.send_sequence(seq, a, layout="binary-matrix"))
    assert summary["frames_out"] == T and summary["ok"] == T and summary["malformed"] == 0
    _compare(recs, ref, range(T))
    assert all(r["status"] == "ok" and not r["invalid"] for r in recs)
    assert np.asarray(recs[0]["obj_rot"]).shape == (3, 3)


def test_disorder_held_and_flagged(setup):
    d, seq, params, cfg = setup
    T, drop = seq.n_frames, 20
    arr = {k: v.copy() for k, v in data.sequence_to_arrays(seq).items()}
    for k in ("imu_acc", "imu_ori", "obj_imu_acc", "obj_imu_ori"):
        arr[k][drop] = np.nan
    np.savez(d / "dropped.npz", **arr)
    ref = _infer_stream(d, d / "dropped.npz", d / "ref_drop.npz", "--on-invalid", "hold")
    order = list(range(T))
    order[5], order[6] = 6, 5  # swapped
    order.insert(12, 10)  # repeated
    order.remove(drop)  # lost
    order.insert(order.index(30), drop)  # ... arrives much later: late
    i = order.index(40)
    assert order[i : i + 3] == [40, 41, 42]
    order[i : i + 3] = [42, 40, 41]  # reordered within the window

    def send(addr):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for junk in (b"", b"IMHO\x01", b"\xff" * 50, b'{"frame": -1}', b"[1, 2]", b'{"frame": 3, "imu_acc": 5}'):
            s.sendto(junk, addr)
        stream.send_sequence(seq, addr, layout="binary-matrix", order=order, sock=s)
        s.close()

    recs, summary = _serve(params, cfg, send)
    assert [r["frame"] for r in recs] == list(range(T))
    assert summary["malformed"] == 6 and summary["duplicate"] == 1 and summary["late"] == 1
    assert summary["missing"] == 1 and recs[drop]["status"] == "missing" and recs[drop]["invalid"]
    assert recs[5]["status"] == "reordered" and recs[40]["status"] == "reordered"
    _compare(recs, ref, range(T))


def test_json_layout_and_cli_errors(setup, capsys):
    d, seq, params, cfg = setup
    acc = np.concatenate([seq.imu_acc[0], seq.obj_imu_acc[:1]])
    ori = np.concatenate([seq.imu_ori[0], seq.obj_imu_ori[:1]])
    for msg in (stream.encode_json(7, acc, ori), stream.encode_binary(7, acc, ori, quaternion=False)):
        kind, n, a, o = stream.decode(msg)
        assert n == 7 and np.array_equal(a, acc) and np.array_equal(o, ori)
    kind, n, a, o = stream.decode(stream.encode_binary(7, acc, ori))  # quaternions
    np.testing.assert_allclose(o, ori, atol=1e-6)
    q = json.loads(stream.encode_json(1, acc, ori))
    from imuhoi_jax import rotations_np as rn

    q["imu_quat"] = rn.matrix_to_quat(ori[:6].astype(np.float64)).tolist()
    q["obj_imu_quat"] = None  # a missing sample
    del q["imu_ori"]
    _, _, a, o = stream.decode(json.dumps(q).encode())
    np.testing.assert_allclose(o[:6], ori[:6], atol=1e-6)
    assert np.isnan(o[6]).all()
    assert stream.decode(b'{"end": true}') == ("end",)
    for argv in (["--listen", "8.8.8.8:9000"], ["--listen", "127.0.0.1:x"], ["--listen", "127.0.0.1:9000", "--out", "tcp://a"]):
        args = cli.build_parser().parse_args(["stream", "--config", str(d / "tiny.json"), "--obj-pos", "0", "0", "0", *argv])
        from imuhoi_jax.commands import stream as cmd

        assert cmd.main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400) | st.builds(lambda b: stream.MAGIC + b, st.binary(max_size=400)))
def test_property_decode_never_crashes(raw):
    try:
        msg = stream.decode(raw)
    except stream.MalformedDatagram:
        return
    assert msg[0] in ("frame", "end")


def test_sequencer_bounded_buffer():
    s = stream.FrameSequencer(window=3, max_wait_s=1.0)
    assert [x[0] for x in s.push(0, "a", 0.0)] == [0]
    assert s.push(2, "c", 0.1) == []  # 1 is late: wait
    assert [(n, st_) for n, _, st_ in s.flush(0.5)] == []  # not waited long enough
    assert [(n, st_) for n, _, st_ in s.flush(1.2)] == [(1, "missing"), (2, "ok")]
    assert s.push(1, "b", 1.3) == [] and s.counts["late"] == 1
    assert [n for n, _, _ in s.push(10, "k", 1.4)] == [3, 4, 5, 6, 7]  # > window behind frame 10: missing
    assert [(n, st_) for n, _, st_ in s.flush(2.5)] == [(8, "missing"), (9, "missing"), (10, "ok")]  # waited out
    assert s.counts["missing"] == 8 and not s.buf
    s.push(11, "l", 2.6)
    s.push(11, "l", 2.7)
    assert s.counts["duplicate"] == 1


def test_cli_stream_json_lines_on_stdout(setup, ref):
    import os
    import subprocess
    import sys
    import time

    d, seq, _, _ = setup
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1]), JAX_PLATFORMS="cpu")
    p = subprocess.Popen([sys.executable, "-m", "imuhoi_jax.cli", "stream", "--config", str(d / "tiny.json"),
                          "--listen", f"127.0.0.1:{port}", "--obj-pos", "0.3", "0", "0.5", "--idle-timeout", "60"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    try:
        deadline = time.time() + 300
        while time.time() < deadline:  # wait for "listening" (after the compilation)
            line = p.stderr.readline()
            if "listening" in line or not line:
                break
        stream.send_sequence(seq, ("127.0.0.1", port), layout="json", fps=200)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    recs = [json.loads(x) for x in out.splitlines()]
    assert len(recs) == seq.n_frames and '"ok": %d' % seq.n_frames in err
    _compare(recs, ref, range(seq.n_frames))
