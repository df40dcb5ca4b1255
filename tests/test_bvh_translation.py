"""BVH position-channel conventions (`io.bvh_translation`) on small clips built by hand: every
expected value below is written out from the two conventions' definitions ("add": OFFSET +
channels; "replace": the channels alone on their axes), not computed by the module. Written to
kill the mutants `experiments/mutation_score.py bvh_translation` found alive (docs/testing.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imuhoi_jax.io.bvh_clip import BVHClip, BVHError
from imuhoi_jax.io.bvh_translation import detect_translation, local_translations, place_at_offsets

ROOT_CH = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
# the child's position channels in a scrambled order, between rotations: column k0 + m must be used
CHILD_CH = ("Zrotation", "Zposition", "Xposition", "Xrotation", "Yposition", "Yrotation")


def _clip(frames, child_offset=(0.0, 8.0, 0.0), translation="add", lines=(3, 9, 15), root_offset=(1.0, 90.0, 2.0),
          grandchild_offset=(0.0, 4.0, 0.0)) -> BVHClip:  # fmt: skip
    """root (6 channels) -> child (CHILD_CH) -> grandchild (3 rotations)."""
    return BVHClip(path="t.bvh", names=["root", "child", "grand"], parents=[-1, 0, 1],
                   offsets=np.array([root_offset, child_offset, grandchild_offset], np.float64),
                   channels=[ROOT_CH, CHILD_CH, ("Zrotation", "Xrotation", "Yrotation")],
                   end_site=[False, False, False], frames=np.asarray(frames, np.float64), frame_time=1 / 30,
                   translation=translation, lines=list(lines) if lines is not None else None)  # fmt: skip


def _frames(n, child_xyz, rng=None):
    """(n, 15) channel values: random root and rotations, the child's position channels = child_xyz
    ((n, 3) in X, Y, Z) placed at their scrambled columns."""
    rng = rng or np.random.default_rng(0)
    f = rng.normal(0, 20, (n, 15))
    xyz = np.broadcast_to(np.asarray(child_xyz, np.float64), (n, 3))
    f[:, 6 + 1], f[:, 6 + 2], f[:, 6 + 4] = xyz[:, 2], xyz[:, 0], xyz[:, 1]
    return f


def test_local_translations_under_each_convention():
    rng = np.random.default_rng(1)
    child = rng.normal(0, 3, (4, 3))
    f = _frames(4, child, rng)
    add = local_translations(_clip(f, translation="add"), f)
    rep = local_translations(_clip(f, translation="replace"), f)
    off = np.array([[1.0, 90.0, 2.0], [0.0, 8.0, 0.0], [0.0, 4.0, 0.0]])
    np.testing.assert_array_equal(add[:, 0], off[0] + f[:, 0:3])
    np.testing.assert_array_equal(add[:, 1], off[1] + child)
    np.testing.assert_array_equal(rep[:, 0], f[:, 0:3])
    np.testing.assert_array_equal(rep[:, 1], child)
    np.testing.assert_array_equal(add[:, 2], np.broadcast_to(off[2], (4, 3)))  # no channels: OFFSET
    np.testing.assert_array_equal(rep[:, 2], np.broadcast_to(off[2], (4, 3)))


@pytest.mark.parametrize("translation", ["add", "replace"])
def test_place_at_offsets_sets_position_channels_only(translation):
    f = np.arange(2 * 15).reshape(2, 15)  # integers: the result must still hold the OFFSET's 0.5
    clip = _clip(f, child_offset=(0.5, 8.25, -1.5), translation=translation)
    out = place_at_offsets(clip, f)
    assert out.dtype == np.float64 and not np.shares_memory(out, f)
    want = f.astype(np.float64)
    if translation == "replace":
        want[:, 0:3] = [1.0, 90.0, 2.0]
        want[:, [7, 8, 10]] = [-1.5, 0.5, 8.25]  # Zposition, Xposition, Yposition
    else:
        want[:, [0, 1, 2, 7, 8, 10]] = 0.0
    np.testing.assert_array_equal(out, want)
    # a pose, not a place: every joint at its OFFSET under the clip's own convention
    np.testing.assert_array_equal(local_translations(clip, out), np.broadcast_to(clip.offsets, (2, 3, 3)))


def test_detect_replace_add_and_no_evidence():
    assert detect_translation(_clip(_frames(3, (0.0, 8.0, 0.0)))) == \
        ("replace", "1 joints' position channels equal their OFFSET")
    assert detect_translation(_clip(_frames(3, (0.0, 0.0, 0.0)))) == ("add", "1 joints' position channels are zero")
    # channels that move on their own (neither 0 nor OFFSET) say nothing; nor does the root, whose
    # channels here equal its OFFSET (a root never votes)
    f = _frames(3, (0.0, 3.0, 0.0))
    f[:, 0:3] = [1.0, 90.0, 2.0]
    assert detect_translation(_clip(f)) == ("add", "no joint below a root tells the readings apart")


def test_detect_uses_the_median_frame_per_frame():
    """Two frames of three at OFFSET (or at zero) and one far off: the median frame votes."""
    far = np.array([[0.0, 8.0, 0.0], [0.0, 8.0, 0.0], [50.0, -40.0, 30.0]])
    assert detect_translation(_clip(_frames(3, far)))[0] == "replace"
    zero = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [50.0, -40.0, 30.0]])
    assert detect_translation(_clip(_frames(3, zero))) == ("add", "1 joints' position channels are zero")


def test_detect_bounds_are_inclusive():
    """rel_tol * |OFFSET| = 0.25 * 8 = 2 exactly: a distance of exactly 2 still votes."""
    assert detect_translation(_clip(_frames(3, (0.0, 10.0, 0.0))), rel_tol=0.25)[0] == "replace"
    assert detect_translation(_clip(_frames(3, (0.0, 2.0, 0.0))), rel_tol=0.25) == \
        ("add", "1 joints' position channels are zero")
    assert detect_translation(_clip(_frames(3, (0.0, 2.5, 0.0))), rel_tol=0.25)[1].startswith("no joint")


def test_detect_skips_a_zero_offset_joint_and_goes_on():
    """A joint with position channels but no OFFSET tells nothing; the joints after it still vote."""
    clip = _clip(_frames(3, (0.0, 8.0, 0.0)))
    clip = dataclasses.replace(clip, names=["root", "zero", "child"], parents=[-1, 0, 1],
                               channels=[ROOT_CH, ("Xposition", "Yposition", "Zposition"), CHILD_CH[:-1]],
                               offsets=np.array([[1.0, 90.0, 2.0], [0.0, 0.0, 0.0], [0.0, 8.0, 0.0]]))  # fmt: skip
    f = np.zeros((3, 14))  # root 6, "zero" 3 (columns 6-8), child 5 (9-13: Zrot, Zpos, Xpos, Xrot, Ypos)
    f[:, 13] = 8.0  # the child's Yposition at its OFFSET
    assert detect_translation(dataclasses.replace(clip, frames=f))[0] == "replace"
    # an OFFSET of exactly 1e-9 is not "no OFFSET": it votes (its channels are zero)
    tiny = dataclasses.replace(clip, offsets=np.array([[1.0, 90.0, 2.0], [1e-9, 0.0, 0.0], [0.0, 5.0, 0.0]]),
                               frames=np.zeros((3, 14)))  # fmt: skip
    assert detect_translation(tiny) == ("add", "2 joints' position channels are zero")


@pytest.mark.parametrize("lines,where", [((3, 9, 15), "t.bvh:9:"), (None, "t.bvh:1:")])
def test_mixed_conventions_are_one_error_naming_both_joints(lines, where):
    clip = _clip(_frames(3, (0.0, 0.0, 0.0)), lines=lines)  # child: zero -> add
    clip = dataclasses.replace(
        clip, channels=[ROOT_CH, CHILD_CH, ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")],
        frames=np.concatenate([clip.frames[:, :12], np.tile([0.0, 4.0, 0.0, 1.0, 2.0, 3.0], (3, 1))], axis=1))  # fmt: skip
    with pytest.raises(BVHError) as e:
        detect_translation(clip)
    msg = str(e.value)
    assert msg.startswith(where) and "\n" not in msg
    assert "'child' are zero (an addition to its OFFSET) but those of 'grand'" in msg
    assert "equal its OFFSET (the whole local translation); pass --translation add|replace to read the file one way" in msg
