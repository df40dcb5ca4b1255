"""GLB / MP4 export (issue 9): the GLB reads back with trimesh (one mesh per drawn frame + floor),
posed geometry at the right places (object by the objects.py convention, contact hands red,
prediction at +1.5 m x), a spec-consistent GLB container and a STEP visibility animation that
shows exactly one frame at every frame time; MP4 without ffmpeg is a clear error naming .gif."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from imuhoi_jax.motion import dataset, objects
from imuhoi_jax.io import export

STRIDE = 4
TOL = 1e-5  # m; float32 vertex storage of positions of a few metres


@pytest.fixture(scope="module")
def seq():
    return dataset.make_sequence(1, 2.0)  # 60 frames


@pytest.fixture(scope="module")
def pred(seq):
    rng = np.random.default_rng(0)
    c = rng.random((seq.n_frames, 2)).astype(np.float32)  # some predicted contacts
    return {"joints": seq.joints + np.float32(0.03), "obj_pos": seq.obj_pos + np.float32(0.1), "contact_prob": c}


@pytest.fixture(scope="module")
def glb(seq, pred, tmp_path_factory):
    path = tmp_path_factory.mktemp("glb") / "scene.glb"
    export.write_glb(seq, path, pred=pred, stride=STRIDE)
    return path


def _read_glb(path):
    """An independent minimal GLB reader: header, JSON chunk, BIN chunk."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    gltf = json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\x00" and 28 + jlen + blen == len(data)
    return gltf, data[28 + jlen : 28 + jlen + blen]


def _colored(mesh, name):
    return mesh.vertices[np.all(mesh.visual.vertex_colors == export.COLORS[name], -1)]


def _segment_distance(x, a, b):
    """Distance of points x (n, 3) to the segment [a, b]."""
    ab = b - a
    u = np.clip((x - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(x - (a + u[:, None] * ab), axis=-1)


def _same_points(a, b, tol=TOL):
    assert len(a) == len(b)
    assert cKDTree(b).query(a)[0].max() < tol and cKDTree(a).query(b)[0].max() < tol


def test_glb_loads_with_one_mesh_per_frame(seq, glb):
    scene = trimesh.load(glb)
    assert isinstance(scene, trimesh.Scene)
    n = math.ceil(seq.n_frames / STRIDE)
    names = [f"frame_{i:04d}" for i in range(n)]
    assert sorted(scene.geometry) == sorted(names + ["floor"])
    assert sorted(scene.graph.nodes_geometry) == sorted(names + ["floor"])
    assert all(len(scene.geometry[k].faces) > 1000 for k in names)  # two figures + two objects per frame


def test_glb_geometry_is_posed(seq, pred, glb):
    scene = trimesh.load(glb, process=False)
    spec = objects.OBJECTS[seq.object]
    q = np.asarray(objects.object_mesh(seq.object).vertices, np.float64)
    n_contact = 0
    for i, t in enumerate(range(0, seq.n_frames, STRIDE)):
        m = scene.geometry[f"frame_{i:04d}"]
        R, p = seq.obj_rot[t].astype(np.float64), seq.obj_pos[t].astype(np.float64)
        # objects.py: world position of an object-frame point q is obj_pos + obj_rot (q - ref)
        _same_points(_colored(m, "gt_object"), (q - spec.ref_point) @ R.T + p)
        _same_points(_colored(m, "pred_object"), (q - spec.ref_point) @ R.T + pred["obj_pos"][t] + export.PRED_OFFSET)
        # red spheres sit on the wrists of the hands in contact (ground truth and prediction)
        red = _colored(m, "contact")
        centres = [seq.joints[t, 20 + k] for k in range(2) if seq.contact[t, k]]
        centres += [pred["joints"][t, 20 + k] + export.PRED_OFFSET for k in range(2)
                    if pred["contact_prob"][t, k] > 0.5]
        assert len(red) == len(centres) * 42  # one icosphere (subdivision 1) per contact hand
        for k, c in enumerate(centres):
            blob = red[k * 42 : (k + 1) * 42]
            np.testing.assert_allclose(blob.mean(0), c, atol=TOL)
            np.testing.assert_allclose(np.linalg.norm(blob - c, axis=-1), export.CONTACT_HAND_RADIUS, atol=TOL)
        n_contact += len(centres)
        # the prediction's skeleton stands at +1.5 m x: every bone-coloured vertex lies on a bone
        # cylinder (distance BONE_RADIUS from a bone segment, or on its axis at a cap) or on the head
        J = pred["joints"][t].astype(np.float64) + export.PRED_OFFSET
        pb = _colored(m, "pred_bone")
        d_seg = np.min([_segment_distance(pb, J[p], J[j]) for j, p in export.BONES], 0)
        on_head = np.abs(np.linalg.norm(pb - J[15], axis=-1) - export.HEAD_RADIUS) < TOL
        assert np.all(on_head | (d_seg < export.BONE_RADIUS + TOL))
        sections = export.CYLINDER_SECTIONS
        assert on_head.sum() == 42 and len(pb) == len(export.BONES) * (2 * sections + 2) + 42
    assert n_contact > 0  # the test sequence has contacts to check


def test_glb_container_and_visibility_animation(seq, glb):
    gltf, binary = _read_glb(glb)
    assert gltf["buffers"][0]["byteLength"] == len(binary)
    for bv in gltf["bufferViews"]:
        assert bv["byteOffset"] + bv["byteLength"] <= len(binary)
    size = {5126: 4, 5125: 4, 5121: 1}
    ncomp = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
    for acc in gltf["accessors"]:
        bv = gltf["bufferViews"][acc["bufferView"]]
        nbytes = acc["count"] * size[acc["componentType"]] * ncomp[acc["type"]]
        assert acc.get("byteOffset", 0) + nbytes <= bv["byteLength"]
    n = math.ceil(seq.n_frames / STRIDE)
    frame_nodes = {k: nd for k, nd in enumerate(gltf["nodes"]) if nd.get("name", "").startswith("frame_")}
    assert len(frame_nodes) == n
    (anim,) = gltf["animations"]
    assert len(anim["channels"]) == n

    def floats(a):
        acc = gltf["accessors"][a]
        bv = gltf["bufferViews"][acc["bufferView"]]
        off = bv["byteOffset"] + acc.get("byteOffset", 0)
        return np.frombuffer(binary, np.float32, acc["count"] * ncomp[acc["type"]], off).reshape(acc["count"], -1)

    times = np.arange(0, seq.n_frames, STRIDE) / seq.fps
    visible = np.zeros((n, n), bool)  # [time i, node]
    for ch in anim["channels"]:
        node = ch["target"]["node"]
        assert ch["target"]["path"] == "scale" and "matrix" not in gltf["nodes"][node]
        smp = anim["samplers"][ch["sampler"]]
        assert smp["interpolation"] == "STEP"
        tin, sout = floats(smp["input"])[:, 0], floats(smp["output"])
        acc = gltf["accessors"][smp["input"]]
        assert acc["min"] == [float(tin.min())] and acc["max"] == [float(tin.max())]
        assert np.all(np.diff(tin) > 0) and len(sout) == len(tin)
        for i, t in enumerate(times):  # glTF STEP: the value of the last keyframe at or before t
            visible[i, int(frame_nodes[node]["name"][6:])] = sout[np.searchsorted(tin, t + 1e-6) - 1, 0] == 1.0
    np.testing.assert_array_equal(visible, np.eye(n, dtype=bool))
    # static viewers: only frame 0 at scale 1
    scales = [frame_nodes[k]["scale"] for k in sorted(frame_nodes, key=lambda k: frame_nodes[k]["name"])]
    assert scales[0] == [1.0, 1.0, 1.0] and all(s == [0.0, 0.0, 0.0] for s in scales[1:])
    assert gltf["asset"]["extras"]["prediction_offset_m"] == [1.5, 0.0, 0.0]


def test_glb_without_prediction_or_animation(seq, tmp_path):
    path = export.write_glb(seq, tmp_path / "gt.glb", stride=30, animate=False, floor=False)
    gltf, _ = _read_glb(path)
    assert "animations" not in gltf and len(gltf["nodes"]) == 2
    scene = trimesh.load(path)
    m = scene.geometry["frame_0001"]
    assert len(_colored(m, "pred_bone")) == 0 and len(_colored(m, "gt_bone")) > 0


def test_glb_bad_input(seq, pred, tmp_path):
    with pytest.raises(ValueError, match="stride"):
        export.write_glb(seq, tmp_path / "a.glb", stride=0)
    short = {k: v[:10] for k, v in pred.items()}
    with pytest.raises(ValueError, match="frames"):
        export.write_glb(seq, tmp_path / "b.glb", pred=short)


def test_mp4_without_ffmpeg_is_a_clear_error(seq, tmp_path, monkeypatch):
    monkeypatch.setattr(export, "ffmpeg_available", lambda: False)
    with pytest.raises(export.FFmpegNotFoundError, match=r"ffmpeg.*\.gif"):
        export.write_mp4(seq, tmp_path / "a.mp4")
    assert isinstance(export.FFmpegNotFoundError("x"), RuntimeError)


@pytest.mark.skipif(not export.ffmpeg_available(), reason="no ffmpeg executable on this machine")
def test_mp4_with_ffmpeg(seq, pred, tmp_path):
    path = export.write_mp4(seq, tmp_path / "a.mp4", pred=pred, stride=20, dpi=40)
    head = path.read_bytes()[:12]
    assert head[4:8] == b"ftyp"
