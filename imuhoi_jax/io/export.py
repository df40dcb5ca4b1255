"""Scene export of a sequence (and a prediction): animated glTF binary (.glb) and MP4 video.

``write_glb(seq, path, pred=None, stride=2)``: one glTF node per drawn frame (every ``stride``-th
frame; ceil(T / stride) nodes named ``frame_0000``, ``frame_0001``, ... after the *drawn* index,
plus a ``floor`` node), each holding ONE merged triangle mesh with vertex colours:

- the ground-truth skeleton: SMPL-24 bones as thin 6-sided cylinders (blue), joints as small
  spheres (dark grey), the head as a larger sphere; a wrist sphere is enlarged and red while that
  hand is in contact (``contact``, or ``contact_prob`` > 0.5 for a prediction);
- the ground-truth object: ``objects.object_mesh(name)`` posed as world = obj_pos + obj_rot (q - ref)
  (``ref`` = the object IMU's mounting point that ``obj_pos`` tracks, objects.py); an object
  outside the catalogue is a 10 cm cube around ``obj_pos``;
- with ``pred``: the predicted skeleton (purple) and object (orange), **offset by +1.5 m along
  world +x** (``PRED_OFFSET``) so that the two stand side by side. A prediction without
  ``obj_rot`` (``imuhoi infer`` writes positions only) takes the sequence's object orientation.

World frame = glTF frame (Y up, right-handed, metres). trimesh writes no glTF animation, so this
module adds one to trimesh's GLB: a STEP-interpolated *scale* channel per frame node (scale 1 on
its frame, 0 otherwise), playing at ``fps / stride`` drawn frames per second, i.e. in real time.
Viewers that play glTF animations (Blender, three.js / gltf-viewer, <model-viewer>, Babylon)
show the motion; static viewers and ``trimesh.load`` see the default pose: frame 0 at scale 1,
all other frame nodes at scale 0 (their meshes are intact; ``trimesh.load(path).geometry`` holds
one mesh per frame). Size: about 20 KB per drawn frame with a prediction, 10 KB without (10 s at
stride 2 with a prediction: ~2.9 MB).

``write_mp4(seq, path, pred=None, fps=10, stride=3)``: the quick-look 3D stick figure of
``imuhoi_jax.evaluation.render`` (its ``_Scene`` drawing code, imported, not copied) written with
matplotlib's ``FFMpegWriter``; needs the ``ffmpeg`` executable, else ``FFmpegNotFoundError``
(a RuntimeError) that suggests a .gif (``render.render_gif``) instead.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from imuhoi_jax.model import body

PRED_OFFSET = np.array([1.5, 0.0, 0.0])  # m, where the prediction stands relative to the ground truth
BONES = tuple((j, p) for j, p in enumerate(body.SMPL_PARENTS) if p >= 0)  # 23 (child, parent)
BONE_RADIUS = 0.012  # m
JOINT_RADIUS = 0.02
HEAD_RADIUS = 0.09
HAND_RADIUS = 0.03
CONTACT_HAND_RADIUS = 0.045
HAND_JOINTS = body.HAND_JOINTS  # (20, 21)
HEAD_JOINT = 15
CYLINDER_SECTIONS = 6
# vertex colours (RGBA uint8)
COLORS = {
    "gt_bone": (31, 78, 156, 255), "pred_bone": (108, 52, 131, 255), "joint": (60, 60, 60, 255),
    "contact": (227, 26, 28, 255), "gt_object": (127, 140, 141, 255), "pred_object": (211, 84, 0, 255),
    "floor": (215, 215, 215, 255),
}  # fmt: skip


class FFmpegNotFoundError(RuntimeError):
    """MP4 export needs the ffmpeg executable, which is not available."""


# ------------------------------------------------------------------------------ inputs
def _views(seq, pred):
    """Reuse the renderer's field extraction (joints from pose + root by FK where needed, object
    pose, contacts); -> (gt view, pred view or None). Views are dicts: joints (T, 24, 3), obj_pos,
    obj_rot, contact (T, 2) bool or None, object name."""
    from imuhoi_jax.evaluation.render import _as_view, _field, _pred_view

    gt = _as_view(seq)
    if gt["obj_pos"] is not None and _field(seq, "obj_rot") is None and _field(seq, "obj_imu_ori") is not None:
        gt["obj_rot"] = np.asarray(_field(seq, "obj_imu_ori"), np.float64).reshape(gt["T"], 3, 3)  # IMU = object frame
    pv = _pred_view(pred, gt) if pred is not None else None
    if pv is not None and pv["obj_pos"] is not None and pv["obj_rot"] is None:
        pv["obj_rot"] = np.tile(np.eye(3), (pv["T"], 1, 1))
    return gt, pv


# ------------------------------------------------------------------------------ geometry
def _unit_cylinder(sections: int = CYLINDER_SECTIONS):
    """A closed prism of radius 1 from z = 0 to z = 1. -> (vertices (2s + 2, 3), faces (4s, 3))."""
    a = np.linspace(0.0, 2.0 * np.pi, sections, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], -1)
    v = np.concatenate([np.c_[ring, np.zeros(sections)], np.c_[ring, np.ones(sections)], [[0, 0, 0], [0, 0, 1]]])
    f = []
    for i in range(sections):
        j = (i + 1) % sections
        f += [(i, j, sections + j), (i, sections + j, sections + i)]  # side (outward)
        f += [(2 * sections, j, i), (2 * sections + 1, sections + i, sections + j)]  # caps
    return v.astype(np.float64), np.asarray(f, np.int64)


def _unit_sphere(subdivisions: int):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)


_TEMPLATES: dict = {}


def _template(name):
    if name not in _TEMPLATES:
        _TEMPLATES[name] = _unit_cylinder() if name == "cylinder" else _unit_sphere(int(name[-1]))
    return _TEMPLATES[name]


def _z_to(d):
    """Rotations taking +z to the unit vectors d (n, 3) (Rodrigues; d = -z handled). -> (n, 3, 3)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    c = d @ z
    K = np.zeros((len(d), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K = K - K.transpose(0, 2, 1)
    fac = 1.0 / np.maximum(1.0 + c, 1e-9)
    R = np.eye(3) + K + (K @ K) * fac[:, None, None]
    flip = c < -1.0 + 1e-9
    R[flip] = np.diag([1.0, -1.0, -1.0])
    return R


class _Builder:
    """Collects vertex / face / colour blocks of one merged mesh."""

    def __init__(self):
        self.v, self.f, self.c, self.n = [], [], [], 0

    def add(self, verts, faces, color):
        verts = np.asarray(verts, np.float64).reshape(-1, 3)
        self.v.append(verts)
        self.f.append(np.asarray(faces, np.int64).reshape(-1, 3) + self.n)
        self.c.append(np.broadcast_to(np.asarray(color, np.uint8), (len(verts), 4)))
        self.n += len(verts)

    def add_instances(self, template, M, t, color):
        """Instances of a template: vertices M[i] @ v + t[i]. M (n, 3, 3), t (n, 3)."""
        tv, tf = _template(template)
        verts = np.einsum("nij,vj->nvi", M, tv) + t[:, None, :]
        faces = tf[None] + (np.arange(len(M)) * len(tv))[:, None, None]
        self.add(verts.reshape(-1, 3), faces.reshape(-1, 3), color)

    def mesh(self):
        import trimesh

        m = trimesh.Trimesh(np.concatenate(self.v), np.concatenate(self.f), process=False)
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.concatenate(self.c))
        return m


def _add_skeleton(b: _Builder, J, contact, bone_color, offset):
    """J (24, 3) world joints; contact (2,) bool or None."""
    J = np.asarray(J, np.float64) + offset
    ch = np.array([j for j, _ in BONES])
    pa = np.array([p for _, p in BONES])
    d = J[ch] - J[pa]
    length = np.linalg.norm(d, axis=-1)
    ok = length > 1e-6
    if ok.any():
        R = _z_to(d[ok] / length[ok, None])
        S = np.zeros((ok.sum(), 3, 3))
        S[:, 0, 0] = S[:, 1, 1] = BONE_RADIUS
        S[:, 2, 2] = length[ok]
        b.add_instances("cylinder", R @ S, J[pa[ok]], bone_color)
    small = [j for j in range(24) if j not in (HEAD_JOINT, *HAND_JOINTS)]
    b.add_instances("sphere0", np.tile(np.eye(3) * JOINT_RADIUS, (len(small), 1, 1)), J[small], COLORS["joint"])
    b.add_instances("sphere1", (np.eye(3) * HEAD_RADIUS)[None], J[[HEAD_JOINT]], bone_color)
    for k, hj in enumerate(HAND_JOINTS):
        on = contact is not None and bool(contact[k])
        r = CONTACT_HAND_RADIUS if on else HAND_RADIUS
        b.add_instances("sphere1", (np.eye(3) * r)[None], J[[hj]], COLORS["contact"] if on else COLORS["joint"])


_OBJ_MESH: dict = {}


def object_vertices_faces(name):
    """The object's mesh in the frame of its reference point: (q - ref) for every vertex q of
    ``objects.object_mesh(name)``; an unknown name: a 10 cm cube centred on the reference point.
    -> (vertices (n, 3), faces (m, 3))."""
    from imuhoi_jax.motion.objects import OBJECTS, object_mesh

    key = name if name in OBJECTS else None
    if key not in _OBJ_MESH:
        if key is None:
            import trimesh

            m = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
            v = np.asarray(m.vertices, np.float64)
        else:
            m = object_mesh(key)
            v = np.asarray(m.vertices, np.float64) - OBJECTS[key].ref_point
        _OBJ_MESH[key] = (v, np.asarray(m.faces, np.int64))
    return _OBJ_MESH[key]


def _add_object(b: _Builder, view, t, color, offset):
    if view["obj_pos"] is None:
        return
    v, f = object_vertices_faces(view["object"])
    R = np.asarray(view["obj_rot"][t], np.float64)
    b.add(v @ R.T + view["obj_pos"][t] + offset, f, color)


def frame_mesh(gt: dict, t: int, pv: dict | None = None):
    """The merged mesh of frame t: ground truth, and the prediction at +PRED_OFFSET. gt / pv:
    views (see ``_views``). -> trimesh.Trimesh with vertex colours."""
    b = _Builder()
    zero = np.zeros(3)
    _add_skeleton(b, gt["joints"][t], None if gt["contact"] is None else gt["contact"][t], COLORS["gt_bone"], zero)
    _add_object(b, gt, t, COLORS["gt_object"], zero)
    if pv is not None:
        c = None if pv["contact"] is None else pv["contact"][t]
        _add_skeleton(b, pv["joints"][t], c, COLORS["pred_bone"], PRED_OFFSET)
        _add_object(b, pv, t, COLORS["pred_object"], PRED_OFFSET)
    return b.mesh()


def _floor_mesh(views):
    pts = [np.asarray(v["joints"], np.float64).reshape(-1, 3) + off for v, off in views]
    pts += [np.asarray(v["obj_pos"], np.float64) + off for v, off in views if v["obj_pos"] is not None]
    pts = np.concatenate(pts)
    pts = pts[np.all(np.isfinite(pts), -1)]
    lo, hi = pts[:, [0, 2]].min(0) - 0.5, pts[:, [0, 2]].max(0) + 0.5
    y = -0.002
    verts = [(lo[0], y, lo[1]), (hi[0], y, lo[1]), (hi[0], y, hi[1]), (lo[0], y, hi[1])]
    b = _Builder()
    b.add(verts, [(0, 2, 1), (0, 3, 2)], COLORS["floor"])  # counter-clockwise seen from above (+y)
    return b.mesh()


# ------------------------------------------------------------------------------ GLB animation
def _glb_split(data: bytes):
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2:
        raise ValueError("not a glTF 2.0 binary")
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    if jtype != b"JSON":
        raise ValueError("GLB: the first chunk is not JSON")
    gltf = json.loads(data[20 : 20 + jlen].decode("utf-8"))
    off = 20 + jlen
    binary = b""
    if off < length:
        blen, btype = struct.unpack_from("<I4s", data, off)
        binary = data[off + 8 : off + 8 + blen] if btype == b"BIN\x00" else b""
    return gltf, binary


def _glb_join(gltf: dict, binary: bytes) -> bytes:
    j = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
    j += b" " * (-len(j) % 4)
    binary += b"\x00" * (-len(binary) % 4)
    total = 12 + 8 + len(j) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(j), b"JSON") + j
            + struct.pack("<I4s", len(binary), b"BIN\x00") + binary)  # fmt: skip


def _add_visibility_animation(gltf: dict, binary: bytes, frame_nodes: list, times: np.ndarray):
    """Append a STEP scale animation: node frame_nodes[i] has scale 1 at times[i], 0 elsewhere.
    Every frame node gets TRS (no matrix) with default scale 1 for i = 0, 0 otherwise."""
    binary = bytearray(binary + b"\x00" * (-len(binary) % 4))
    start = len(binary)
    accessors = gltf.setdefault("accessors", [])
    view = len(gltf.setdefault("bufferViews", []))
    samplers, channels, chunks, offset = [], [], [], 0
    n = len(frame_nodes)

    def accessor(arr, kind):
        nonlocal offset
        arr = np.ascontiguousarray(arr, np.float32)
        acc = {"bufferView": view, "byteOffset": offset, "componentType": 5126, "count": int(arr.shape[0]),
               "type": kind}  # fmt: skip
        if kind == "SCALAR":
            acc["min"], acc["max"] = [float(arr.min())], [float(arr.max())]
        chunks.append(arr.tobytes())
        offset += arr.nbytes
        accessors.append(acc)
        return len(accessors) - 1

    for i, node in enumerate(frame_nodes):
        if i == 0:
            t, s = [times[0], times[1]], [1.0, 0.0]
        elif i == n - 1:
            t, s = [times[0], times[i]], [0.0, 1.0]
        else:
            t, s = [times[0], times[i], times[i + 1]], [0.0, 1.0, 0.0]
        a_in = accessor(np.asarray(t), "SCALAR")
        a_out = accessor(np.repeat(np.asarray(s)[:, None], 3, 1), "VEC3")
        samplers.append({"input": a_in, "output": a_out, "interpolation": "STEP"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": "scale"}})
        nd = gltf["nodes"][node]
        if "matrix" in nd:
            M = np.asarray(nd.pop("matrix"), np.float64).reshape(4, 4)
            if not np.allclose(M, np.eye(4)):
                raise ValueError("frame node with a non-identity matrix")
        nd["scale"] = [1.0, 1.0, 1.0] if i == 0 else [0.0, 0.0, 0.0]
    binary += b"".join(chunks)
    gltf["bufferViews"].append({"buffer": 0, "byteOffset": start, "byteLength": offset})
    gltf["buffers"][0]["byteLength"] = len(binary)
    gltf.setdefault("animations", []).append({"name": "sequence", "samplers": samplers, "channels": channels})
    return bytes(binary)


def write_glb(seq, path, pred=None, stride: int = 2, fps: float | None = None, animate: bool = True,
              floor: bool = True):  # fmt: skip
    """Write an (animated) glTF binary of ``seq`` and optionally ``pred`` (module docstring).

    seq: ``data.Sequence`` or a mapping with ``joints`` (T, 24, 3) or ``pose`` + ``root``,
    optional ``obj_pos`` / ``obj_rot`` / ``object`` / ``contact``; pred: the same kind of thing
    (``imuhoi infer`` output: ``joints``, ``obj_pos``, ``contact_prob``), same T. stride: draw
    every stride-th frame (>= 1). fps: playback rate of the source frames (default: seq's ``fps``
    or 30); animate: add the visibility animation (else all frame nodes at scale 1, overlaid);
    floor: add a flat floor quad at y = 0 (node ``floor``). -> path.
    """
    import trimesh

    if int(stride) < 1:
        raise ValueError(f"write_glb: stride must be >= 1, found {stride}")
    gt, pv = _views(seq, pred)
    if fps is None:
        from imuhoi_jax.evaluation.render import _field

        f = _field(seq, "fps")
        fps = 30.0 if f is None else float(np.asarray(f))
    if fps <= 0:
        raise ValueError(f"write_glb: fps must be > 0, found {fps}")
    frames = list(range(0, gt["T"], int(stride)))
    scene = trimesh.Scene()
    names = []
    for i, t in enumerate(frames):
        name = f"frame_{i:04d}"
        scene.add_geometry(frame_mesh(gt, t, pv), node_name=name, geom_name=name)
        names.append(name)
    if floor:
        views = [(gt, np.zeros(3))] + ([(pv, PRED_OFFSET)] if pv is not None else [])
        scene.add_geometry(_floor_mesh(views), node_name="floor", geom_name="floor")
    gltf, binary = _glb_split(scene.export(file_type="glb"))
    gltf["asset"]["extras"] = {
        "generator": "imuhoi_jax.io.export.write_glb", "source_frames": [int(t) for t in (frames[0], frames[-1])],
        "stride": int(stride), "fps": float(fps), "prediction": pv is not None,
        "prediction_offset_m": PRED_OFFSET.tolist() if pv is not None else None,
    }  # fmt: skip
    node_of = {nd.get("name"): k for k, nd in enumerate(gltf["nodes"])}
    missing = [n for n in names if n not in node_of]
    if missing:  # pragma: no cover - trimesh changed its node naming
        raise RuntimeError(f"write_glb: trimesh wrote no node named {missing[0]!r}")
    if animate and len(frames) > 1:
        times = np.asarray(frames, np.float64) / fps
        binary = _add_visibility_animation(gltf, binary, [node_of[n] for n in names], times)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(_glb_join(gltf, binary))
    return path


# ------------------------------------------------------------------------------ MP4
def ffmpeg_available() -> bool:
    """True when matplotlib can find ffmpeg: on PATH, at rcParams["animation.ffmpeg_path"], or the
    binary shipped inside the optional ``imageio-ffmpeg`` package (``pip install imuhoi-jax[video]``)."""
    import matplotlib
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        return True
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return animation.writers.is_available("ffmpeg")


def write_mp4(seq, path, pred=None, fps: float = 10.0, stride: int = 3, size=(3.2, 3.4), dpi: int = 100,
              bitrate: int | None = None):  # fmt: skip
    """Write an MP4 (H.264 via ffmpeg) of ``seq`` (every ``stride``-th frame played at ``fps``:
    ceil(T / stride) video frames); with ``pred``, ground truth (left) and prediction (right) side
    by side, drawn with ``render``'s stick-figure scene. Frame size (panels * size[0] * dpi,
    size[1] * dpi) pixels, rounded down to even numbers (H.264 needs them). -> path.

    Raises ``FFmpegNotFoundError`` when matplotlib finds no ffmpeg executable (install ffmpeg, or
    point ``matplotlib.rcParams["animation.ffmpeg_path"]`` at one, or write a .gif with
    ``render.render_gif`` / ``imuhoi render --out FILE.gif``).
    """
    import matplotlib
    from matplotlib.animation import FFMpegWriter

    from imuhoi_jax.evaluation.render import animate

    if not ffmpeg_available():
        raise FFmpegNotFoundError(
            f"write_mp4 {path}: MP4 needs the ffmpeg executable, which matplotlib cannot find "
            f"(rcParams['animation.ffmpeg_path'] = {matplotlib.rcParams['animation.ffmpeg_path']!r}). "
            "Install ffmpeg (e.g. `apt install ffmpeg` or `conda install ffmpeg`), or write a GIF instead: "
            "`imuhoi render --out FILE.gif` / imuhoi_jax.evaluation.render.render_gif(...)"
        )  # fmt: skip
    if int(stride) < 1:
        raise ValueError(f"write_mp4: stride must be >= 1, found {stride}")
    if fps <= 0:
        raise ValueError(f"write_mp4: fps must be > 0, found {fps}")
    gt, pv = _views(seq, pred)
    writer = FFMpegWriter(fps=fps, codec="libx264", bitrate=bitrate, extra_args=["-pix_fmt", "yuv420p"])
    return animate([gt] + ([pv] if pv is not None else []), path, writer, stride, size, dpi, even_pixels=True,
                   save_kwargs={"dpi": dpi})  # fmt: skip
