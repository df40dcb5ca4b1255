"""What the dataset readers produce (``Motion``, ``SmplParams``, ``ObjectPart``, ``Item``) and the
converter options (``ConvertOptions``, the ``imuhoi convert`` flags)."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from imuhoi_jax.io.convert.axes import UP_AXES
from imuhoi_jax.io.convert.contact import LabelConfig


@dataclasses.dataclass
class SmplParams:
    """SMPL-family parameters of one recording (source frame).

    betas: (B,) shape (per-frame fits are averaged by the readers); pose: (T, J, 3) axis-angle
    local rotations over the model's joints (SMPL-H: J = 52 = root + 21 body + 2 x 15 hand);
    trans: (T, 3) the model translation (smplx's ``transl``); gender: 'male' | 'female' | 'neutral'.
    kinds: the body-model kinds whose joint layout matches ``pose``.
    """

    betas: np.ndarray
    pose: np.ndarray
    trans: np.ndarray
    gender: str = "neutral"
    kinds: tuple = ("smplh",)


@dataclasses.dataclass
class ObjectPart:
    """A rigid piece of the object mesh: world vertex = scale * rot @ vertices + trans.

    vertices: (V, 3) in the part's frame; rot: (T, 3, 3); trans: (T, 3); scale: (T,) or None (= 1).
    """

    vertices: np.ndarray
    rot: np.ndarray
    trans: np.ndarray
    scale: np.ndarray | None = None


@dataclasses.dataclass
class Motion:
    """One recording as read from a dataset, in the dataset's world frame and frame rate.

    Human, one of: ``offsets`` (24, 3) + ``pose`` (T, 24, 3, 3) local + ``root`` (T, 3) (a skeleton
    carried by the dataset; ``smpl`` may then add a mesh for the IMU vertices), or ``smpl`` alone.
    Object: ``obj_pos`` (T, 3) reference point, ``obj_rot`` (T, 3, 3) object-to-world,
    ``parts`` its mesh (empty: unknown), optional real object IMU ``obj_imu_acc`` (T, 3) (world
    frame, m/s²) and ``obj_imu_ori`` (T, 3, 3) sensor-to-world.
    ``up``: the source frame's up axis (``UP_AXES``) or 'auto' (detect from the body).
    ``group``: recordings of one group always land in the same split. ``info``: into the manifest.
    """

    name: str
    fps: float
    obj_pos: np.ndarray
    obj_rot: np.ndarray
    up: str = "auto"
    offsets: np.ndarray | None = None
    pose: np.ndarray | None = None
    root: np.ndarray | None = None
    smpl: SmplParams | None = None
    parts: list = dataclasses.field(default_factory=list)
    obj_imu_acc: np.ndarray | None = None
    obj_imu_ori: np.ndarray | None = None
    dataset: str = ""
    subject: str = ""
    object: str = ""
    activity: str = ""
    group: str = ""
    info: dict = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(np.shape(self.obj_pos)[0])


@dataclasses.dataclass
class Item:
    """One unit the reader can load: a name, its split group and a loader -> list[Motion]."""

    name: str
    group: str
    load: Callable[[], list]
    split: str | None = None  # train / test fixed by the dataset, or None (generated)
    info: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ConvertOptions:
    """Converter options (the ``imuhoi convert`` flags).

    fps: output frame rate. source_fps: the dataset's frame rate where it has no field (None =
        the dataset default). up_axis: source up axis or 'auto' / None (= the dataset default).
    floor: 'auto' (lowest mesh vertex, else lowest foot joint - 0.02 m, placed at y = 0) | 'keep'
        | None (= dataset default). crop: splits cut into windows ('train', 'val', 'test').
    crop_s: window length range, s. long: also keep the whole test sequences as split 'long'
        when test is cropped. val_frac: share of train (groups) moved to val. test_frac: share
        of the sequences in test where the dataset has no split. seed: split and crop seed.
    synth_object_imu: synthesise the object IMU even when the dataset has a real one.
    obj_imu_gravity: real object IMU acceleration: 'auto' (remove g when the median vertical
        component is beyond ±g/2) | 'remove' | 'keep'.
    limit: convert only the first N recordings (after sorting), for trials.
    """

    fps: float = 30.0
    source_fps: float | None = None
    up_axis: str | None = None
    floor: str | None = None
    crop: tuple = ()
    crop_s: tuple = (5.0, 10.0)
    long: bool = True
    val_frac: float = 0.1
    test_frac: float = 0.2
    seed: int = 0
    synth_object_imu: bool = False
    obj_imu_gravity: str = "auto"
    labels: LabelConfig = LabelConfig()
    limit: int | None = None
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self):
        if not self.fps > 0:
            raise ValueError(f"fps is {self.fps}, expected > 0")
        if self.source_fps is not None and not self.source_fps > 0:
            raise ValueError(f"source fps is {self.source_fps}, expected > 0")
        if self.up_axis not in (None, "auto") + UP_AXES:
            raise ValueError(f"up axis {self.up_axis!r}, expected 'auto' or one of {UP_AXES}")
        if self.floor not in (None, "auto", "keep"):
            raise ValueError(f"floor {self.floor!r}, expected 'auto' or 'keep'")
        bad = set(self.crop) - {"train", "val", "test"}
        if bad:
            raise ValueError(f"crop splits {sorted(bad)} unknown, expected train / val / test")
        lo, hi = self.crop_s
        if not 0 < lo <= hi:
            raise ValueError(f"crop lengths {self.crop_s}, expected 0 < min <= max seconds")
        if not 0 <= self.val_frac < 1 or not 0 <= self.test_frac < 1:
            raise ValueError("val_frac and test_frac must be in [0, 1)")
        if self.obj_imu_gravity not in ("auto", "remove", "keep"):
            raise ValueError(f"obj_imu_gravity {self.obj_imu_gravity!r}, expected auto/remove/keep")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["crop"], d["crop_s"] = list(self.crop), list(self.crop_s)
        d.pop("progress")
        d.pop("overwrite")
        return d
