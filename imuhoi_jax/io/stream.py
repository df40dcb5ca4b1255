"""Live streaming: sensor frames in as UDP datagrams, the jitted per-frame step, JSON lines out.

Datagram layouts (one datagram = one frame of all seven sensors, order ``inputs.SENSOR_NAMES``:
pelvis, left_lower_leg, right_lower_leg, head, left_forearm, right_forearm, object; orientations
sensor-to-world in the Y-up world of ``imuhoi import-imu``, accelerations world-frame free
acceleration in m/s²):

- **binary** (little-endian): header ``<4sBBHI`` = magic ``b"IMHO"``, version 1, flags (bit 0:
  orientations are quaternions w, x, y, z; else 3x3 matrices row-major), sensor count 7, frame
  number (uint32, wraps); then per sensor acc (3 float32) and orientation (4 or 9 float32).
  208 bytes with quaternions, 348 with matrices. NaN marks a sensor sample as missing.
- **JSON** (UTF-8 object): ``{"frame": n, "imu_acc": [6][3], "imu_ori": [6][3][3] | "imu_quat":
  [6][4], "obj_imu_acc": [3], "obj_imu_ori": [3][3] | "obj_imu_quat": [4]}``; ``null`` for a
  sensor's sample marks it missing. ``{"end": true}`` stops the server (after the frames it holds).

Sequencing (``FrameSequencer``): frames run through the model in frame-number order. A frame
that arrives after a later one waits in a reorder buffer of ``window`` frames (status
"reordered"); a frame still absent when ``window`` later frames have arrived, or after
``max_wait_s``, is *missing*: the model holds every sensor's last valid sample for it
(``model.step`` does, and flags ``invalid``), status "missing". A frame that arrives after its
slot was run ("late") or twice ("duplicate") is dropped and counted; so is a malformed datagram
(and logged). Nothing a sender does can stop the loop except ``{"end": true}``; every loop is
bounded by ``idle_timeout_s`` / ``max_frames``.

Output: one JSON object per frame (``output_record``): frame, status, invalid, latency_ms (from
the datagram that completed the frame to the line being written), pose (24, 3, 3), root,
joints (24, 3), obj_pos, obj_rot (the object IMU orientation the model used), the three object
hypotheses, contact_prob, contact_prior, gate_weights, foot_contact_prob, obj_vel.
"""

from __future__ import annotations

import collections
import json
import math
import socket
import struct
import sys
import time

import numpy as np

MAGIC, VERSION, N_SENSORS = b"IMHO", 1, 7
HEADER = struct.Struct("<4sBBHI")
FLAG_QUAT = 1
LOOPBACK = ("127.0.0.1", "localhost", "::1")
OUT_KEYS = ("pose", "root", "joints", "obj_pos", "obj_pos_fk_left", "obj_pos_fk_right", "obj_pos_imu",
            "contact_prob", "contact_prior", "gate_weights", "foot_contact_prob", "obj_vel")  # fmt: skip


class MalformedDatagram(ValueError):
    """A datagram that is not a valid frame; the message says why."""


# ----------------------------------------------------------------------------------- encoding


def encode_binary(frame: int, acc, ori, quaternion: bool = True) -> bytes:
    """acc (7, 3); ori (7, 3, 3) (sent as quaternions when ``quaternion``) -> datagram bytes."""
    from imuhoi_jax import rotations_np as rn

    acc = np.asarray(acc, np.float32).reshape(N_SENSORS, 3)
    ori = np.asarray(ori, np.float64).reshape(N_SENSORS, 3, 3)
    if quaternion:
        ok = np.isfinite(ori).all((1, 2))
        q = np.full((N_SENSORS, 4), np.nan)
        q[ok] = rn.matrix_to_quat(ori[ok])
        o = q.astype(np.float32)
    else:
        o = ori.astype(np.float32).reshape(N_SENSORS, 9)
    body = np.concatenate([acc, o], 1).astype("<f4")
    return HEADER.pack(MAGIC, VERSION, FLAG_QUAT if quaternion else 0, N_SENSORS, int(frame) % 2**32) + body.tobytes()


def encode_json(frame: int, acc, ori) -> bytes:
    """The JSON layout with matrices; NaN samples become null."""
    acc = np.asarray(acc, np.float64).reshape(N_SENSORS, 3)
    ori = np.asarray(ori, np.float64).reshape(N_SENSORS, 3, 3)
    val = lambda a: a.tolist() if np.isfinite(a).all() else None
    return json.dumps({"frame": int(frame), "imu_acc": [val(a) for a in acc[:6]], "imu_ori": [val(o) for o in ori[:6]],
                       "obj_imu_acc": val(acc[6]), "obj_imu_ori": val(ori[6])}).encode()  # fmt: skip


def _json_array(v, shape, what):
    if v is None:
        return np.full(shape, np.nan, np.float32)
    try:
        a = np.asarray(v, np.float64)
    except (ValueError, TypeError):
        raise MalformedDatagram(f"'{what}' is not an array of numbers") from None
    if a.shape != shape or a.dtype.kind not in "fiu":
        raise MalformedDatagram(f"'{what}' has shape {a.shape}, expected {shape}")
    return a.astype(np.float32)


def _quats_to_rot(q):
    from imuhoi_jax import rotations_np as rn

    q = np.asarray(q, np.float64)
    out = np.full(q.shape[:-1] + (3, 3), np.nan)
    n = np.linalg.norm(np.where(np.isfinite(q), q, 0.0), axis=-1)
    ok = np.isfinite(q).all(-1) & (np.abs(n - 1.0) < 0.1)
    out[ok] = rn.quat_to_matrix(q[ok])
    return out.astype(np.float32)


def decode(datagram: bytes):
    """-> ("frame", frame_no, acc (7, 3) float32, ori (7, 3, 3) float32) or ("end",).
    Raises ``MalformedDatagram``."""
    if len(datagram) >= 4 and datagram[:4] == MAGIC:
        if len(datagram) < HEADER.size:
            raise MalformedDatagram(f"binary header truncated ({len(datagram)} bytes)")
        _, ver, flags, n, frame = HEADER.unpack_from(datagram)
        if ver != VERSION or n != N_SENSORS:
            raise MalformedDatagram(f"binary version {ver} / {n} sensors, expected version {VERSION} / {N_SENSORS}")
        k = 4 if flags & FLAG_QUAT else 9
        want = HEADER.size + N_SENSORS * (3 + k) * 4
        if len(datagram) != want:
            raise MalformedDatagram(f"binary frame of {len(datagram)} bytes, expected {want}")
        v = np.frombuffer(datagram, "<f4", offset=HEADER.size).reshape(N_SENSORS, 3 + k).astype(np.float32)
        acc = v[:, :3]
        ori = _quats_to_rot(v[:, 3:]) if k == 4 else v[:, 3:].reshape(N_SENSORS, 3, 3)
        return "frame", int(frame), acc, ori
    try:
        msg = json.loads(datagram.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise MalformedDatagram(f"neither the binary layout nor JSON ({type(e).__name__})") from None
    if not isinstance(msg, dict):
        raise MalformedDatagram(f"JSON {type(msg).__name__}, expected an object")
    if msg.get("end") is True:
        return ("end",)
    fr = msg.get("frame")
    if not isinstance(fr, int) or isinstance(fr, bool) or fr < 0:
        raise MalformedDatagram(f"'frame' is {fr!r}, expected an integer >= 0")
    acc_b = msg.get("imu_acc")
    if not isinstance(acc_b, list) or len(acc_b) != 6:
        raise MalformedDatagram("'imu_acc' must be a list of 6 samples (or null per sensor)")
    acc = np.stack([_json_array(a, (3,), f"imu_acc[{i}]") for i, a in enumerate(acc_b)]
                   + [_json_array(msg.get("obj_imu_acc"), (3,), "obj_imu_acc")])  # fmt: skip
    if "imu_quat" in msg:
        qb = msg["imu_quat"]
        if not isinstance(qb, list) or len(qb) != 6:
            raise MalformedDatagram("'imu_quat' must be a list of 6 quaternions (or null per sensor)")
        q = np.stack([_json_array(a, (4,), f"imu_quat[{i}]") for i, a in enumerate(qb)]
                     + [_json_array(msg.get("obj_imu_quat"), (4,), "obj_imu_quat")])  # fmt: skip
        ori = _quats_to_rot(q)
    else:
        ob = msg.get("imu_ori")
        if not isinstance(ob, list) or len(ob) != 6:
            raise MalformedDatagram("'imu_ori' (or 'imu_quat') must be a list of 6 orientations (or null per sensor)")
        ori = np.stack([_json_array(a, (3, 3), f"imu_ori[{i}]") for i, a in enumerate(ob)]
                       + [_json_array(msg.get("obj_imu_ori"), (3, 3), "obj_imu_ori")])  # fmt: skip
    return "frame", fr, acc, ori


# ----------------------------------------------------------------------------------- sequencing


class FrameSequencer:
    """Puts frames into frame-number order (module docstring). ``push`` / ``flush`` / ``finish``
    return the frames ready to run: lists of (frame_no, payload or None for missing, status)."""

    def __init__(self, window: int = 3, max_wait_s: float = 0.1):
        self.window, self.max_wait_s = int(window), float(max_wait_s)
        self.next = None
        self.buf = {}  # frame_no -> (payload, status, t_arrival)
        self.status = {}  # frame number -> how it was run, for the recent frames
        self.counts = collections.Counter()

    def _d(self, n):  # signed distance n - next, modulo 2**32
        return ((n - self.next + 2**31) % 2**32) - 2**31

    def push(self, n: int, payload, now: float):
        if self.next is None:
            self.next = n
        d = self._d(n)
        if d < 0 or n in self.buf:
            kind = "duplicate" if n in self.buf or self.status.get(n) in ("ok", "reordered") else "late"
            self.counts[kind] += 1
            return []
        if d > 100000:  # a jump this far is a restart of the sender, not a gap to hold across
            self.counts["restart"] += 1
            out = self.finish()
            self.next = n
            self.buf[n] = (payload, "ok", now)
            return out + self._drain(now)
        status = "reordered" if any(self._d(m) > d for m in self.buf) else "ok"
        self.buf[n] = (payload, status, now)
        return self._drain(now)

    def _emit(self, n, payload, status, out):
        out.append((n, payload, status))
        self.counts[status] += 1
        self.status[n] = status
        if len(self.status) > 2048:
            for old in list(self.status)[:1024]:
                del self.status[old]
        self.next = (n + 1) % 2**32

    def _drain(self, now, force=False):
        out = []
        while self.buf:
            if self.next in self.buf:
                p, s, _ = self.buf.pop(self.next)
                self._emit(self.next, p, s, out)
                continue
            ahead = max(self._d(m) for m in self.buf)
            waited = now - min(t for _, _, t in self.buf.values())
            if force or ahead >= self.window or waited > self.max_wait_s:
                self._emit(self.next, None, "missing", out)
                continue
            break
        return out

    def flush(self, now: float):
        """Frames whose wait ran out (call when no datagram came for a while)."""
        return self._drain(now) if self.buf else []

    def finish(self):
        """Everything still buffered, gaps as missing (at the end of the stream)."""
        return self._drain(math.inf, force=True)


# ----------------------------------------------------------------------------------- the model


class StreamRunner:
    """The model, one frame at a time: ``make_step`` (parameters baked in, jitted), S0 from the
    calibration (``calibration.initial_state``) or, without one, the rest pose facing the first
    frame's pelvis heading with the object at ``obj_pos`` (as ``imuhoi infer --calibrated-init``)."""

    def __init__(self, params, cfg, calib=None, obj_pos=None, height: float = 1.75):
        from imuhoi_jax.io import calibration
        from imuhoi_jax.model import pipeline as model

        self.params, self.cfg = params, cfg
        self.calib = None if calib is None else calibration.load_calibration(calib)
        if self.calib is None and obj_pos is None:
            raise ValueError("the stream needs the object's start position: --obj-pos X Y Z, or a calibration "
                             "made with --obj-pos")  # fmt: skip
        if self.calib is not None and obj_pos is None and self.calib["obj_pos"] is None:
            raise ValueError("the calibration has no object start position: pass --obj-pos X Y Z")
        self.obj_pos, self.height = obj_pos, float(height)
        self.step = model.make_step(params, cfg)
        self.carry = None

    def _prepare(self, acc, ori):
        if self.calib is None:
            return acc, ori
        from imuhoi_jax.io import calibration

        a = {"imu_acc": acc[None, :6], "imu_ori": ori[None, :6], "obj_imu_acc": acc[None, 6], "obj_imu_ori": ori[None, 6]}
        c = calibration.apply_calibration(a, self.calib)
        return (np.concatenate([c["imu_acc"][0], c["obj_imu_acc"][0][None]]),
                np.concatenate([c["imu_ori"][0], c["obj_imu_ori"][0][None]]))  # fmt: skip

    def _init(self, acc, ori):
        import jax

        from imuhoi_jax.io import calibration
        from imuhoi_jax.model import inputs, pipeline as model

        if self.calib is not None:
            init = calibration.initial_state(self.calib, obj_pos=self.obj_pos)
        else:
            pelvis, obj = ori[0], ori[6]
            heading = inputs.heading_rotation(pelvis) if np.isfinite(pelvis).all() else None
            obj_rot = obj if np.isfinite(obj).all() else None
            init = inputs.init_from_calibration(self.obj_pos, height=self.height, obj_rot=obj_rot, heading=heading)
        self.carry = jax.jit(model.init_carry, static_argnums=1)(self.params, self.cfg, init)

    def warmup(self):
        """Compile the step (and S0) on a neutral frame, then forget it: the first real frame
        then runs in milliseconds instead of waiting for XLA."""
        self.run(np.zeros((7, 3), np.float32), np.tile(np.eye(3, dtype=np.float32), (7, 1, 1)))
        self.carry = None

    def run(self, acc, ori):
        """One frame: acc (7, 3), ori (7, 3, 3) float32, NaN where missing (None: all missing).
        -> (dict of numpy outputs, the object orientation used (3, 3))."""
        from imuhoi_jax.model import inputs

        if acc is None:
            acc = np.full((7, 3), np.nan, np.float32)
            ori = np.full((7, 3, 3), np.nan, np.float32)
        acc, ori = self._prepare(np.asarray(acc, np.float32), np.asarray(ori, np.float32))
        if self.carry is None:
            self._init(acc, ori)
        frame = inputs.Frame(imu_acc=acc[:6].astype(np.float32), imu_ori=ori[:6].astype(np.float32),
                             obj_acc=acc[6].astype(np.float32), obj_ori=ori[6].astype(np.float32))  # fmt: skip
        self.carry, o = self.step(self.carry, frame)
        out = {k: np.asarray(getattr(o, k)) for k in OUT_KEYS + ("invalid_frame",)}
        return out, np.asarray(self.carry.last_valid.obj_ori)


def output_record(n, status, out, obj_rot, latency_ms) -> dict:
    rec = {"frame": int(n), "status": status, "invalid": bool(out["invalid_frame"]),
           "latency_ms": None if latency_ms is None else round(float(latency_ms), 3)}  # fmt: skip
    for k in OUT_KEYS:
        rec[k] = out[k].tolist()
    rec["obj_rot"] = obj_rot.tolist()
    return rec


# ----------------------------------------------------------------------------------- the server


def parse_address(text: str, what: str, allow_remote: bool = False):
    """"HOST:PORT" -> (host, port); non-loopback hosts only with ``allow_remote``."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9763")
    if host not in LOOPBACK and not allow_remote:
        raise ValueError(f"{what} {text!r}: only loopback addresses ({', '.join(LOOPBACK)}) unless --allow-remote")
    return host, int(port)


def parse_out(out: str, allow_remote: bool = False):
    """--out "-" -> None (stdout); "udp://HOST:PORT" -> (host, port)."""
    if out == "-":
        return None
    if not out.startswith("udp://"):
        raise ValueError(f"--out {out!r}: expected udp://HOST:PORT or -")
    return parse_address(out[6:], "--out", allow_remote)


class StreamServer:
    """UDP in, JSON lines out. ``serve()`` runs until ``{"end": true}``, ``max_frames`` output
    frames, or ``idle_timeout_s`` without a datagram; -> summary dict."""

    def __init__(self, runner: StreamRunner, listen, out="-", window: int = 3, max_wait_s: float = 0.1,
                 idle_timeout_s: float = 30.0, max_frames: int | None = None, log=sys.stderr, allow_remote=False,
                 sock=None):  # fmt: skip
        self.runner = runner
        self.seq = FrameSequencer(window, max_wait_s)
        self.idle_timeout_s, self.max_frames, self.log = float(idle_timeout_s), max_frames, log
        host, port = parse_address(listen, "--listen", allow_remote) if sock is None else (None, None)
        if sock is None:
            sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            sock.bind((host, port))
        self.sock = sock
        self.address = sock.getsockname()
        self.out_addr, self.out_sock = parse_out(out, allow_remote), None
        if self.out_addr is not None:
            self.out_sock = socket.socket(socket.AF_INET6 if ":" in self.out_addr[0] else socket.AF_INET,
                                          socket.SOCK_DGRAM)  # fmt: skip
        self.counts = collections.Counter()
        self.latencies = []

    def _log(self, msg):
        if self.log is not None:
            print(f"imuhoi stream: {msg}", file=self.log, flush=True)

    def _write(self, rec):
        line = json.dumps(rec, separators=(",", ":"))
        if self.out_sock is None:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()
        else:
            try:
                self.out_sock.sendto(line.encode(), self.out_addr)
            except OSError as e:
                self.counts["send_errors"] += 1
                if self.counts["send_errors"] <= 3:
                    self._log(f"sending a frame to {self.out_addr} failed: {e}")

    def _run(self, ready, t_recv):
        for n, payload, status in ready:
            acc, ori = (None, None) if payload is None else payload
            out, obj_rot = self.runner.run(acc, ori)
            lat = None
            if payload is not None and t_recv is not None:
                lat = (time.perf_counter() - t_recv) * 1e3
                self.latencies.append(lat)
            self._write(output_record(n, status, out, obj_rot, lat))
            self.counts["frames_out"] += 1

    def serve(self) -> dict:
        self.sock.settimeout(0.02)
        last = time.perf_counter()
        t_start = None
        while self.max_frames is None or self.counts["frames_out"] < self.max_frames:
            try:
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                now = time.perf_counter()
                if now - last > self.idle_timeout_s:
                    self._log(f"no datagram for {self.idle_timeout_s:g} s: stopping")
                    break
                self._run(self.seq.flush(now), None)
                continue
            now = time.perf_counter()
            last = now
            t_start = t_start or now
            self.counts["datagrams"] += 1
            try:
                msg = decode(data)
            except MalformedDatagram as e:
                self.counts["malformed"] += 1
                m = self.counts["malformed"]
                if m <= 10 or m % 100 == 0:
                    self._log(f"malformed datagram #{m} ({len(data)} bytes): {e}")
                continue
            if msg[0] == "end":
                break
            _, n, acc, ori = msg
            self._run(self.seq.push(n, (acc, ori), now), now)
        self._run(self.seq.finish(), None)
        wall = time.perf_counter() - (t_start or time.perf_counter())
        lat = np.asarray(self.latencies)
        summary = {
            "frames_out": self.counts["frames_out"], "datagrams": self.counts["datagrams"],
            "malformed": self.counts["malformed"], "send_errors": self.counts["send_errors"],
            **{k: self.seq.counts[k] for k in ("ok", "reordered", "missing", "late", "duplicate", "restart")},
            "wall_s": round(wall, 3),
            "latency_ms_p50": float(np.percentile(lat, 50)) if len(lat) else None,
            "latency_ms_p99": float(np.percentile(lat, 99)) if len(lat) else None,
        }  # fmt: skip
        self.sock.close()
        if self.out_sock is not None:
            self.out_sock.close()
        return summary


def send_sequence(seq, address, layout: str = "binary", fps: float | None = None, order=None, end: bool = True,
                  sock=None) -> int:  # fmt: skip
    """Send the frames of a schema-1 sequence (``data.Sequence`` / mapping) to ``address``
    (host, port) as datagrams of ``layout`` "binary" (quaternions), "binary-matrix" or "json", in ``order`` (default 0..T-1; indices may repeat or be left out),
    at ``fps`` frames per second (None: as fast as possible), then ``{"end": true}``. -> datagrams sent."""
    get = (lambda k: seq[k]) if isinstance(seq, dict) else (lambda k: getattr(seq, k))
    acc = np.concatenate([np.asarray(get("imu_acc")), np.asarray(get("obj_imu_acc"))[:, None]], 1)
    ori = np.concatenate([np.asarray(get("imu_ori")), np.asarray(get("obj_imu_ori"))[:, None]], 1)
    own = sock is None
    sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    order = range(acc.shape[0]) if order is None else order
    t0, n = time.perf_counter(), 0
    for k, t in enumerate(order):
        if layout == "json":
            msg = encode_json(t, acc[t], ori[t])
        elif layout in ("binary", "binary-matrix"):
            msg = encode_binary(t, acc[t], ori[t], quaternion=layout == "binary")
        else:
            raise ValueError(f"layout: expected binary, binary-matrix or json, found {layout!r}")
        if fps:
            delay = t0 + k / fps - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        sock.sendto(msg, address)
        n += 1
    if end:
        sock.sendto(b'{"end": true}', address)
    if own:
        sock.close()
    return n
