"""The real-motion library shipped with the package, and physically consistent augmentations.

``imuhoi_jax/assets/cmu_motion.npz`` holds 46 clips of real optical motion capture (CMU subjects
02, 03, 05, 06; 5.6 minutes; built by ``experiments/build_motion_library.py`` with
``imuhoi_jax.io.bvh.retarget``), at 30 fps on the SMPL-24 tree: int16 quaternions of the local
rotations, float32 root, one offsets table per clip. Splits are by subject (`SUBJECT_SPLITS`):
subject 06 is the real **test** split (never trained on, never used for model selection),
subject 03 validation, 02 and 05 training.

Augmentations act on the body motion *before* IMU synthesis, so the IMUs stay consistent with
the motion: `mirror` (left-right; the IMU slots swap because the sensors follow the mirrored
bones), `time_warp` (0.8-1.25x, slerp resampling), `rotate_heading`, `redraw_body` (new bone
lengths through the same rotations, root trajectory scaled with the legs, floor re-found).

CREDIT: "The data used in this project was obtained from mocap.cs.cmu.edu. The database was
created with funding from NSF EIA-0196217."
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
from pathlib import Path

import numpy as np

from imuhoi_jax.model import body

LIBRARY_PATH = Path(__file__).resolve().parents[1] / "assets" / "cmu_motion.npz"
FPS = 30.0
QUAT_SCALE = 32767.0
CREDIT = ("The data used in this project was obtained from mocap.cs.cmu.edu. The database was "
          "created with funding from NSF EIA-0196217.")
SUBJECT_SPLITS = {"002": "train", "005": "train", "003": "val", "006": "test"}
_MIRROR = [body.JOINT_NAMES.index(n.replace("left", "#").replace("right", "left").replace("#", "right"))
           for n in body.JOINT_NAMES]
_M = np.diag([-1.0, 1.0, 1.0])
FOOT_CLEARANCE = 0.02  # m, the lowest foot joint above the floor (bvh.retarget's clearance)


@dataclasses.dataclass
class Clip:
    """One body motion at ``fps``: pose (T, 24, 3, 3) local rotations, root (T, 3), offsets (24, 3)
    (float64); name, subject, description, split."""

    name: str
    subject: str
    description: str
    split: str
    pose: np.ndarray
    root: np.ndarray
    offsets: np.ndarray
    fps: float = FPS

    @property
    def n_frames(self) -> int:
        return int(self.pose.shape[0])

    def joints(self):
        """-> (global_rot (T, 24, 3, 3), joints (T, 24, 3))."""
        from imuhoi_jax.io.convert.common import forward_kinematics_np

        return forward_kinematics_np(self.offsets, self.pose, self.root)

    def replace(self, **kw) -> "Clip":
        return dataclasses.replace(self, **kw)


@functools.lru_cache(maxsize=2)
def _load(path: str):
    from imuhoi_jax.io.convert.common import quat_to_matrix_np

    try:
        z = np.load(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: the real-motion library is missing (build it with "
                                "experiments/build_motion_library.py)") from None
    meta = json.loads(str(z["meta"]))
    clips = []
    for c in meta["clips"]:
        n = c["name"]
        q = z[f"{n}/quat"].astype(np.float64) / meta["quat_scale"]
        clips.append(Clip(n, c["subject"], c["description"], c["split"], quat_to_matrix_np(q),
                          z[f"{n}/root"].astype(np.float64), z[f"{n}/offsets"].astype(np.float64),
                          float(meta["fps"])))
    return tuple(clips), meta


def load_library(split: str | None = None, path=None) -> list[Clip]:
    """The shipped clips (of one split: "train", "val" or "test"; None = all), in name order."""
    clips, _ = _load(str(path or LIBRARY_PATH))
    if split is not None and split not in ("train", "val", "test"):
        raise ValueError(f"load_library: split must be 'train', 'val', 'test' or None, found {split!r}")
    return [c for c in clips if split is None or c.split == split]


def library_meta(path=None) -> dict:
    return _load(str(path or LIBRARY_PATH))[1]


def resolve_libraries(libraries=None) -> list[Path]:
    """Real-motion library files named by a training config: None or [] -> the shipped CMU
    library; each entry ``"cmu"`` (the shipped one), a ``.npz`` file, or a folder holding one
    ``*_motion.npz`` (a library built outside the package with its LICENSE and credit,
    experiments/build_motion_library.py). FileNotFoundError naming the entry otherwise."""
    out = []
    for lib in libraries or ["cmu"]:
        if lib == "cmu":
            out.append(LIBRARY_PATH)
            continue
        p = Path(lib)
        if p.is_dir():
            found = sorted(p.glob("*_motion.npz"))
            if len(found) != 1:
                raise FileNotFoundError(f"real-motion library {lib}: expected one *_motion.npz in the folder, "
                                        f"found {len(found)} (build it with experiments/build_motion_library.py)")
            p = found[0]
        if not p.is_file():
            raise FileNotFoundError(f"real-motion library {lib}: no such file or folder (build it with "
                                    "experiments/build_motion_library.py)")
        out.append(p)
    return out


def load_libraries(libraries=None, split: str | None = None) -> list[Clip]:
    """`load_library` over every library of `resolve_libraries` (clips of one split), in order."""
    return [c for p in resolve_libraries(libraries) for c in load_library(split, p)]


def library_credits(libraries=None) -> list[dict]:
    """Name, credit and license of each library (``meta``: ``name``, ``credit``, ``license``)."""
    out = []
    for p in resolve_libraries(libraries):
        m = library_meta(p)
        out.append({"path": str(p) if p != LIBRARY_PATH else "imuhoi_jax/assets/cmu_motion.npz",
                    "name": m.get("name", "cmu"), "credit": m.get("credit", CREDIT),
                    "license": m.get("license", "CMU Graphics Lab Motion Capture Database terms (free to use)")})
    return out


# ---------------------------------------------------------------------------------- augmentations
def mirror(c: Clip) -> Clip:
    """Left-right mirror (x -> -x): joints swap sides, rotations are conjugated by diag(-1, 1, 1)."""
    pose = _M @ c.pose[:, _MIRROR] @ _M
    return c.replace(pose=pose, root=c.root @ _M, offsets=c.offsets[_MIRROR] @ _M, name=c.name + "~m")


def rotate_heading(c: Clip, yaw: float) -> Clip:
    """The whole motion turned by ``yaw`` (rad) about +Y through the origin."""
    from imuhoi_jax.motion.synth_motion import rot_axis

    R = rot_axis(1, yaw)
    pose = c.pose.copy()
    pose[:, 0] = R @ pose[:, 0]
    return c.replace(pose=pose, root=c.root @ R.T)


def time_warp(c: Clip, factor: float) -> Clip:
    """Played ``factor`` times faster (0.8-1.25: slower to faster), resampled to the same fps:
    T' ~ T / factor frames, quaternion interpolation of the rotations, linear for the root."""
    from imuhoi_jax.io.convert.common import Resampler

    if not 0.5 <= factor <= 2.0:
        raise ValueError(f"time_warp: factor {factor} outside [0.5, 2]")
    rs = Resampler(c.n_frames, c.fps * factor, c.fps)
    return c.replace(pose=rs.rotations(c.pose), root=rs.positions(c.root))


def floor_align(c: Clip, clearance: float = FOOT_CLEARANCE) -> Clip:
    """Shift the root vertically so the 1st percentile of the lowest foot joint sits at ``clearance``."""
    _, j = c.joints()
    low = float(np.percentile(j[:, [7, 8, 10, 11], 1].min(1), 1.0))
    return c.replace(root=c.root + np.array([0.0, clearance - low, 0.0]))


def redraw_body(c: Clip, rng, height_scale=(0.88, 1.12), proportion_sd: float = 0.04) -> Clip:
    """New bone lengths: the offsets scaled by one overall factor and per-segment factors (mirror
    pairs alike), the same local rotations, the root trajectory scaled with the leg length, the
    floor found again."""
    s = float(rng.uniform(*height_scale))
    seg = np.exp(rng.normal(0.0, proportion_sd, 24))
    seg = 0.5 * (seg + seg[_MIRROR])  # symmetric body
    off = c.offsets * s * seg[:, None]
    leg = lambda o: np.linalg.norm(o[[4, 7]], axis=-1).sum()  # thigh + shank
    k = leg(off) / leg(c.offsets)
    root = c.root.copy()
    root[:, [0, 2]] = root[:1, [0, 2]] + (root[:, [0, 2]] - root[:1, [0, 2]]) * k
    root[:, 1] *= k
    off[0] = c.offsets[0] * k
    return floor_align(c.replace(offsets=off, root=root))


def reverse(c: Clip) -> Clip:
    """Played backwards: a forward walk becomes a backward one, the feet still planted."""
    return c.replace(pose=c.pose[::-1].copy(), root=c.root[::-1].copy(), name=c.name + "~r")


def crouch(c: Clip, deg: float, plant_s: float = 0.1, shank_deg: float | None = None) -> Clip:
    """A more crouched gait: both thighs flexed by ``deg`` about the pelvis's lateral axis, both
    shanks turned back by ``shank_deg`` (default ``deg``) about it (the knees bend by ``deg`` +
    ``shank_deg``), the feet keep their world orientation. The root follows the standing foot, so
    that foot stays where it stood: the root moves by minus the displacement the change gives the
    lower foot (left / right blended by their height difference, smoothed over ``plant_s``). Bone
    lengths are unchanged. ``deg``, ``shank_deg`` in [0, 45]. Not exact while both feet are down:
    the same flexion lifts a front foot and lowers a back one, so in double support the feet end a
    few cm off the floor or below it (`augment` floor-aligns the result)."""
    from imuhoi_jax.motion.synth_motion import rot_axis

    shank_deg = deg if shank_deg is None else shank_deg
    for name, v in (("deg", deg), ("shank_deg", shank_deg)):
        if not 0.0 <= v <= 45.0:
            raise ValueError(f"crouch: {name} {v} outside [0, 45]")
    g, j = c.joints()
    G0 = g[:, 0]
    back = G0 @ rot_axis(0, np.radians(shank_deg)) @ np.swapaxes(G0, -1, -2)  # about the pelvis's x, world
    pose = c.pose.copy()
    for hip, knee, ankle in ((1, 4, 7), (2, 5, 8)):
        pose[:, hip] = rot_axis(0, -np.radians(deg)) @ c.pose[:, hip]  # knee forward
        g_thigh = G0 @ pose[:, hip]
        g_shank = back @ g[:, knee]
        pose[:, knee] = np.swapaxes(g_thigh, -1, -2) @ g_shank
        pose[:, ankle] = np.swapaxes(g_shank, -1, -2) @ g[:, ankle]
    _, j2 = c.replace(pose=pose).joints()
    left = _left_stands(j, c.fps, plant_s)[:, None]
    d = j2[:, body.FOOT_JOINTS] - j[:, body.FOOT_JOINTS]
    root = c.root - (left * d[:, 0] + (1.0 - left) * d[:, 1])
    tag = f"~c{deg:.0f}" if shank_deg == deg else f"~c{deg:.0f}/{shank_deg:.0f}"
    return c.replace(pose=pose, root=root, name=c.name + tag)


def _left_stands(j, fps: float, plant_s: float):
    """How much the left foot is the standing one, from the feet's height difference (1 cm
    scale), smoothed over ``plant_s``. j (T, 24, 3) world joints. -> (T,) in [0, 1]."""
    lf, rf = body.FOOT_JOINTS
    left = 1.0 / (1.0 + np.exp(np.clip((j[:, lf, 1] - j[:, rf, 1]) / 0.01, -50, 50)))
    k = max(1, round(plant_s * fps))
    return np.convolve(np.pad(left, (k // 2, k - 1 - k // 2), mode="edge"), np.ones(k) / k, mode="valid")


def stride(c: Clip, k: float, plant_s: float = 0.1, knee_k: float | None = None) -> Clip:
    """Shorter (``k`` < 1) or longer steps at the same cadence: each hip's and knee's local
    rotation keeps its clip mean M and has its deviation from it scaled, M exp(k log(Mᵀ R)) (the
    knees by ``knee_k`` when given: a knee that swings more than the hip above it); the ankles keep
    their local rotation. The root's horizontal velocity loses the change the edit gives the
    standing foot's velocity (left / right blended as in `crouch`), so the standing foot stays
    planted and the path shrinks or grows with the steps; its height follows the standing foot
    frame by frame. ``k``, ``knee_k`` in [0.5, 1.5]."""
    from imuhoi_jax.rotations_np import mean_rotation
    from imuhoi_jax.motion.synth_motion import R_to_aa, aa_to_R

    knee_k = k if knee_k is None else knee_k
    for name, v in (("k", k), ("knee_k", knee_k)):
        if not 0.5 <= v <= 1.5:
            raise ValueError(f"stride: {name} {v} outside [0.5, 1.5]")
    pose = c.pose.copy()
    for jt, f in ((1, k), (2, k), (4, knee_k), (5, knee_k)):  # hips, knees
        M = mean_rotation(c.pose[:, jt])
        pose[:, jt] = M @ aa_to_R(f * R_to_aa(M.T @ c.pose[:, jt]))
    _, j = c.joints()
    _, j2 = c.replace(pose=pose).joints()
    left = _left_stands(j, c.fps, plant_s)[:, None]
    d = j2[:, body.FOOT_JOINTS] - j[:, body.FOOT_JOINTS]
    dd = np.diff(d, axis=0, prepend=d[:1])  # how the edit changes each foot's per-frame step
    root = c.root.copy()
    root[:, [0, 2]] -= np.cumsum(left * dd[:, 0] + (1.0 - left) * dd[:, 1], 0)[:, [0, 2]]
    root[:, 1] -= (left * d[:, 0] + (1.0 - left) * d[:, 1])[:, 1]
    tag = f"~s{k:.2f}" if knee_k == k else f"~s{k:.2f}/{knee_k:.2f}"
    return c.replace(pose=pose, root=root, name=c.name + tag)


def augment(c: Clip, rng, mirror_p: float = 0.5, warp=(0.8, 1.25), heading: bool = True,
            redraw: bool = True, reverse_p: float = 0.0, crouch_p: float = 0.0, crouch_deg=(0.0, 15.0),
            crouch_shank_rel=None, stride_p: float = 0.0, stride_k=(0.6, 1.05), stride_knee_rel=None) -> Clip:
    """Random mirror, time warp (log-uniform in ``warp``), heading and body; with ``reverse_p``,
    ``crouch_p`` and ``stride_p`` > 0 also `reverse`, `crouch` (uniform in ``crouch_deg``; with
    ``crouch_shank_rel`` the shanks turn back by deg times a draw uniform in it) and
    `stride` (uniform in ``stride_k``; with ``stride_knee_rel`` the knees' factor is k times a
    draw uniform in it, clipped to [0.5, 1.5]). Deterministic in rng; the draws of the last three
    come after the others, each only when its probability is > 0, so without them a seed gives the
    clip it gave before they existed."""
    if rng.random() < mirror_p:
        c = mirror(c)
    if warp is not None:
        c = time_warp(c, float(np.exp(rng.uniform(np.log(warp[0]), np.log(warp[1])))))
    if heading:
        c = rotate_heading(c, float(rng.uniform(-np.pi, np.pi)))
    if redraw:
        c = redraw_body(c, rng)
    if reverse_p > 0 and rng.random() < reverse_p:
        c = reverse(c)
    if crouch_p > 0 and rng.random() < crouch_p:
        deg = float(rng.uniform(*crouch_deg))
        shank = None if crouch_shank_rel is None else deg * float(rng.uniform(*crouch_shank_rel))
        c = floor_align(crouch(c, deg, shank_deg=shank))
    if stride_p > 0 and rng.random() < stride_p:
        k = float(rng.uniform(*stride_k))
        knee_k = None if stride_knee_rel is None else float(np.clip(k * rng.uniform(*stride_knee_rel), 0.5, 1.5))
        c = floor_align(stride(c, k, knee_k=knee_k))
    return c


def crop(c: Clip, start: int, n: int) -> Clip:
    """Frames [start, start + n), the root moved so that frame 0's pelvis is above the origin."""
    sl = slice(int(start), int(start) + int(n))
    root = c.root[sl].copy()
    root[:, [0, 2]] -= root[:1, [0, 2]]
    return c.replace(pose=c.pose[sl], root=root)


# ------------------------------------------------------------------------ real-motion HOI data
REAL_SPLIT = {"train": "train", "val": "val", "test": "test"}  # dataset split -> library split
MIN_TRAIN_FRAMES = 126  # a training crop holds one whole 120-frame window


def real_motion_fn(split: str, augment_motion: bool, compose_config=None, clips=None, libraries=None,
                   library_shares=None, motion_augment=None):
    """A ``dataset.make_sequence`` motion function on the library clips of ``split`` (of
    ``libraries``, `resolve_libraries`): the seed picks a clip (weighted by length; with
    ``library_shares``, one share per library, each library's clips together weigh its share, among
    the libraries that have clips in the split), optional augmentation (`augment`, with the keyword
    arguments ``motion_augment``), a crop of the
    requested duration (the whole clip when shorter) and an HOI composition (``compose.compose``)."""
    from imuhoi_jax.motion.compose import ComposeConfig, compose

    if clips is not None:
        by_lib = [list(clips)]
    else:
        by_lib = [load_library(REAL_SPLIT[split], p) for p in resolve_libraries(libraries)]
    if library_shares is not None and len(library_shares) != len(by_lib):
        raise ValueError(f"library_shares: {len(library_shares)} shares for {len(by_lib)} libraries")
    pool = [c for lib in by_lib for c in lib]
    if not pool:
        raise ValueError(f"real_motion_fn: the library has no clips in split {split!r}")
    cc = compose_config or ComposeConfig()
    aug = dict(motion_augment or {})
    bad = sorted(set(aug) - (set(inspect.signature(augment).parameters) - {"c", "rng"}))
    if bad:
        raise ValueError(f"motion_augment: unknown keys {bad} (see realmotion.augment)")
    w = np.array([c.n_frames for c in pool], np.float64)
    if library_shares is not None:
        share = [float(s) if lib else 0.0 for s, lib in zip(library_shares, by_lib)]
        w = np.concatenate([np.array([c.n_frames for c in lib], np.float64) / max(sum(c.n_frames for c in lib), 1)
                            * s for s, lib in zip(share, by_lib)])

    def fn(seed, duration_s, fps, _synth_config=None):
        if abs(fps - FPS) > 1e-6:
            raise ValueError(f"the real-motion library is at {FPS:g} fps, asked for {fps:g}")
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC4D]))
        for _ in range(20):
            c = pool[int(rng.choice(len(pool), p=w / w.sum()))]
            if augment_motion:
                c = augment(c, rng, **aug)
            if not augment_motion or c.n_frames >= MIN_TRAIN_FRAMES:
                break
        n = min(c.n_frames, int(round(duration_s * fps)))
        start = int(rng.integers(0, c.n_frames - n + 1))
        return compose(crop(c, start, n), rng, cc)

    fn.__name__ = f"real_motion_fn[{split}]"
    return fn


def build_mixed_dataset(out_dir, n_train: int, n_val: int, n_test: int, n_long: int, seed: int,
                        real_share: float = 0.5, noise=None, train_noise=None, progress: bool = True,
                        overwrite: bool = False, compose_config=None, name: str = "imuhoi-mixed",
                        libraries=None, library_shares=None, motion_augment=None) -> dict:
    """The training mixture: in each of train / val / test, the first round(n * (1 - real_share))
    sequences are procedural (exactly those of ``dataset.build_dataset`` with the same seed) and
    the rest real-motion HOI (clips of that split of ``libraries``, `resolve_libraries`: the
    shipped CMU library by default; subject-disjoint; train clips augmented by `augment` with the
    keyword arguments ``motion_augment``); ``long`` is
    procedural. -> manifest (written) with ``real_share``, the libraries' credits and licenses,
    each sequence's ``source`` and, when given, ``motion_augment``."""
    import time

    from tqdm import tqdm

    from imuhoi_jax.io import data
    from imuhoi_jax.motion import dataset

    if not 0.0 <= real_share <= 1.0:
        raise ValueError(f"build_mixed_dataset: real_share must be in [0, 1], found {real_share}")
    counts = {"train": n_train, "val": n_val, "test": n_test, "long": n_long}
    for s, n in counts.items():
        if int(n) != n or n < 0:
            raise ValueError(f"build_mixed_dataset: n_{s} is {n!r}, expected an integer >= 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dataset._clear_dataset_dir(out, overwrite)
    from imuhoi_jax.motion.synth import SynthConfig, generate_motion

    synth_cfg = SynthConfig()
    cc = compose_config
    fns = {s: real_motion_fn(s, s == "train", cc, libraries=libraries, library_shares=library_shares,
                             motion_augment=motion_augment)
           for s in ("train", "val", "test") if counts[s] and real_share > 0}
    credits = library_credits(libraries)
    splits = {s: [] for s in dataset.SPLITS}
    seqs = {}
    t0 = time.perf_counter()
    total = 0
    with tqdm(total=sum(counts.values()), desc="mixed data", unit="seq", disable=not progress) as bar:
        for split in dataset.SPLITS:
            lo, hi = dataset.LONG_DURATION_S if split == "long" else dataset.TRAIN_DURATION_S
            n = int(counts[split])
            n_synth = n if split == "long" else int(round(n * (1.0 - real_share)))
            nz = train_noise if split == "train" else noise
            for i in range(n):
                nm = f"{split}_{i:04d}"
                sd = dataset.derive_seeds(seed, split, i)
                real = i >= n_synth
                fn = fns[split] if real else generate_motion
                seq = dataset.make_sequence(sd["motion_seed"], lo + (hi - lo) * sd["u"], FPS, synth_cfg, nz,
                                            name=nm, motion_fn=fn, noise_seed=sd["noise_seed"], dataset=name)
                data.save_sequence(seq, out / f"{nm}.npz", validate=False)
                splits[split].append(nm)
                seqs[nm] = {"split": split, "source": seq.subject.split("_")[0] if real else "synth",
                            "motion_seed": sd["motion_seed"], "noise_seed": sd["noise_seed"],
                            "duration_s": round(seq.duration_s, 6), "n_frames": seq.n_frames,
                            "object": seq.object, "activity": seq.activity, "subject": seq.subject}
                total += seq.n_frames
                bar.update(1)
    from imuhoi_jax import __version__
    from imuhoi_jax.motion.compose import ComposeConfig

    manifest = {
        "schema": data.SCHEMA, "name": name,
        "source": "mixed: imuhoi_jax.motion.synth.generate_motion and imuhoi_jax.motion.compose on the real-motion "
                  f"libraries {', '.join(c['name'] for c in credits)} (imuhoi_jax.motion.realmotion) + "
                  "imuhoi_jax.motion.imu.synthesize_imus; " + " ".join(c["credit"] for c in credits),
        "libraries": credits, "library_shares": library_shares,
        "created_by": f"imuhoi_jax {__version__} (imuhoi_jax.motion.realmotion.build_mixed_dataset)",
        "fps": FPS, "seed": int(seed), "real_share": float(real_share), "splits": splits,
        "generator": synth_cfg.to_dict(), "compose": (cc or ComposeConfig()).to_dict(),
        "real_subjects": {s: sorted({c.subject for c in load_libraries(libraries, s)}) for s in ("train", "val", "test")},
        "noise": {s: (None if z is None else z.to_dict())
                  for s, z in {s: (train_noise if s == "train" else noise) for s in dataset.SPLITS}.items()},
        "durations_s": {"train_val_test": list(dataset.TRAIN_DURATION_S), "long": list(dataset.LONG_DURATION_S)},
        "n_frames": total, "sequences": seqs, "sha256": data.dataset_hash(out, list(seqs)),
    }
    if motion_augment:
        manifest["motion_augment"] = dict(motion_augment)
    data.write_manifest(out, manifest)
    manifest["build_seconds"] = time.perf_counter() - t0
    return manifest
