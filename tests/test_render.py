"""Quick-look renderer (imuhoi_jax.evaluation.render) and the `imuhoi render` command: output files open with
PIL and have the documented frame counts and pixel sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from imuhoi_jax.evaluation import render
from imuhoi_jax.motion.synth import generate_motion


@pytest.fixture(scope="module")
def motion():
    return generate_motion(11, 1.5)  # 45 frames


def _sequence_file(motion, path):
    """A schema-1 sequence file (IMU fields are placeholders: the renderer draws ground truth)."""
    from imuhoi_jax.io import data

    T = motion["pose"].shape[0]
    eye = np.eye(3, dtype=np.float32)
    seq = data.Sequence(
        imu_acc=np.zeros((T, 6, 3), np.float32), imu_ori=np.tile(eye, (T, 6, 1, 1)),
        obj_imu_acc=np.zeros((T, 3), np.float32), obj_imu_ori=np.tile(eye, (T, 1, 1)), fps=30.0,
        pose=motion["pose"], root=motion["root"], joints=motion["joints"], offsets=motion["offsets"],
        obj_pos=motion["obj_pos"], obj_rot=motion["obj_rot"], contact=motion["contact"],
        foot_contact=motion["foot_contact"], obj_moving=motion["obj_moving"], name="t", dataset="synth",
        object=motion["object"], subject=motion["subject"], activity=motion["activity"],
    )  # fmt: skip
    data.save_sequence(seq, path)
    return seq


def test_gif_frames_and_size(motion, tmp_path):
    out = render.render_gif(motion, tmp_path / "a.gif", stride=4, fps=8, size=(3.0, 3.5), dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == math.ceil(45 / 4)
        assert im.size == (int(3.0 * 40), int(3.5 * 40))


def test_gif_with_prediction_side_by_side(motion, tmp_path):
    pred = {"joints": motion["joints"] + 0.05, "obj_pos": motion["obj_pos"] + 0.1,
            "contact_prob": motion["contact"].astype(np.float32)}  # fmt: skip
    out = render.render_gif(motion, tmp_path / "b.gif", pred=pred, stride=9, size=(3.0, 3.5), dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 5
        assert im.size == (2 * int(3.0 * 40), int(3.5 * 40))
        # the two panels differ (the prediction is offset), the image is not blank
        a = np.asarray(im.convert("L"), np.float32)
        assert a.std() > 1.0
        assert np.abs(a[:, : a.shape[1] // 2] - a[:, a.shape[1] // 2 :]).mean() > 0.1


def test_contact_sheet_png(motion, tmp_path):
    out = render.render_contact_sheet(motion, tmp_path / "c.png", n_frames=3, size=(2.0, 2.5), dpi=50)
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (3 * 100, 125)


def _red_pixels(path):
    px = np.asarray(Image.open(path).convert("RGB"), np.int16)
    return int(((np.abs(px[..., 0] - 0xE3) < 30) & (px[..., 1] < 70) & (px[..., 2] < 70)).sum())


def test_contact_is_highlighted(motion, tmp_path):
    """A hand in contact is drawn as a large red marker; without contact there is none."""
    base = {k: motion[k] for k in ("joints", "obj_pos", "obj_rot", "object")}
    T = motion["joints"].shape[0]
    on = render.render_contact_sheet({**base, "contact": np.ones((T, 2), bool)}, tmp_path / "on.png", n_frames=1, dpi=60)
    off = render.render_contact_sheet({**base, "contact": np.zeros((T, 2), bool)}, tmp_path / "off.png", n_frames=1, dpi=60)
    assert _red_pixels(on) > 20 and _red_pixels(off) == 0


def test_contact_sheet_from_sequence_and_pose_only(motion, tmp_path):
    seq = _sequence_file(motion, tmp_path / "s.npz")
    render.render_contact_sheet(seq, tmp_path / "d.png", n_frames=2, dpi=30)
    # pose + root (+ offsets) without joints: the renderer runs FK itself
    only = {k: motion[k] for k in ("pose", "root", "offsets", "obj_pos", "obj_rot", "object")}
    render.render_contact_sheet(only, tmp_path / "e.png", n_frames=2, dpi=30)
    assert (tmp_path / "d.png").stat().st_size > 0 and (tmp_path / "e.png").stat().st_size > 0


def test_bad_input_errors(motion, tmp_path):
    with pytest.raises(ValueError, match="joints"):
        render.render_contact_sheet({"obj_pos": motion["obj_pos"]}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="obj_pos"):
        render.render_contact_sheet({"joints": motion["joints"], "obj_pos": motion["obj_pos"][:5]}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="frames"):
        render.render_gif(motion, tmp_path / "x.gif", pred={"joints": motion["joints"][:10]})


def test_cli_render(motion, tmp_path, capsys):
    from imuhoi_jax import cli

    _sequence_file(motion, tmp_path / "s.npz")
    np.savez(tmp_path / "pred.npz", joints=motion["joints"], obj_pos=motion["obj_pos"])
    out = tmp_path / "o.gif"
    rc = cli.main(["render", "--input", str(tmp_path / "s.npz"), "--pred", str(tmp_path / "pred.npz"),
                   "--out", str(out), "--stride", "15"])  # fmt: skip
    assert rc == 0
    with Image.open(out) as im:
        assert im.n_frames == 3 and im.size[0] > im.size[1]  # two panels side by side
    rc = cli.main(["render", "--input", str(tmp_path / "s.npz"), "--out", str(tmp_path / "o.png"), "--frames", "2"])
    assert rc == 0 and (tmp_path / "o.png").is_file()
    rc = cli.main(["render", "--input", str(tmp_path / "s.npz"), "--out", str(tmp_path / "o.glb"), "--stride", "15"])
    assert rc == 0 and (tmp_path / "o.glb").stat().st_size > 1000
    rc = cli.main(["render", "--input", str(tmp_path / "s.npz"), "--out", str(tmp_path / "o.avi")])
    assert rc == 2 and ".gif" in capsys.readouterr().err  # unknown format: the error lists the known ones
    rc = cli.main(["render", "--input", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "m.gif")])
    assert rc == 2 and "not found" in capsys.readouterr().err
