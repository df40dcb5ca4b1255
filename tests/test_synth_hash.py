"""The synthetic data stay the same across refactors of the generator (issue 16).

Bit-identical digests do not survive a change of CPU: numpy picks its transcendental kernels by
the instruction set (AVX-512 or AVX2), and the generated floats differ in their last bits. The
reference is therefore a fingerprint compared with a tolerance far below any change of behaviour
and far above rounding: for every array its shape and dtype, its discrete values exactly (contact
flags, names), and for floats every 127th element plus the float64 sum and absolute sum.

``tests/fixtures/synth_reference.npz`` was written by ``python tests/test_synth_hash.py --write``
on an AMD EPYC (AVX2) at commit ec2793f, whose exact digests there (dataset 247ff587..., motion
088c388a...) equal those of main 8854e53, before ``synth.py`` became the ``synth`` package, on
the same machine. Disabling numpy's AVX2 kernels (``NPY_DISABLE_CPU_FEATURES=X86_V3``) moved
the generated motion by at most 2.2e-15. A deliberate change of the generator's output must
rewrite the fixture and say so in its commit message.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from imuhoi_jax.motion import dataset
from imuhoi_jax.motion.synth import ACTIVITIES, generate_motion

REFERENCE = Path(__file__).parent / "fixtures" / "synth_reference.npz"
STRIDE = 127
ATOL, RTOL = 1e-5, 1e-5  # per sampled element; float32 rounding is ~1e-7 relative


def _motions() -> dict:
    """generate_motion(s, 6.0) for s in 0..39 -> {"motion/<s>/<key>": array}."""
    out, shown = {}, set()
    for s in range(40):
        r = generate_motion(s, 6.0)
        shown.update(r["activity"].split("+"))
        out.update({f"motion/{s}/{k}": np.asarray(v) for k, v in r.items()})
    assert shown == set(ACTIVITIES)  # the reference covers every activity
    return out


def _dataset(directory) -> dict:
    """build_dataset(directory, 6, 2, 2, 1, seed=16, long_duration_s=(20, 30)) -> {"dataset/<file>/<key>": array},
    with the manifest as "dataset/manifest", less the sha256 of the file bytes, the build time and
    ``created_by`` (the package version and the builder's module path: provenance, not data)."""
    m = dataset.build_dataset(directory, 6, 2, 2, 1, seed=16, progress=False, long_duration_s=(20.0, 30.0))
    m = {k: v for k, v in m.items() if k not in ("sha256", "build_seconds", "created_by")}
    out = {"dataset/manifest": np.asarray(json.dumps(m, sort_keys=True))}
    for f in sorted(Path(directory).glob("*.npz")):
        with np.load(f) as z:
            out.update({f"dataset/{f.stem}/{k}": z[k] for k in z.files})
    return out


def _fingerprint(arrays: dict) -> dict:
    """{name: array} -> {name/field: array}: shape, dtype, and the exact values or the float sample and sums."""
    fp = {}
    for name, a in arrays.items():
        fp[f"{name}/shape"] = np.asarray(a.shape, np.int64)
        fp[f"{name}/dtype"] = np.asarray(a.dtype.str)
        if a.dtype.kind in "fc":
            a64 = a.astype(np.float64)
            fp[f"{name}/sample"] = a.reshape(-1)[::STRIDE]
            fp[f"{name}/sums"] = np.array([a64.sum(), np.abs(a64).sum()])
        else:
            fp[f"{name}/exact"] = a
    return fp


def _close(key: str, found, ref) -> bool:
    if key.endswith("/sample"):
        return np.allclose(found, ref, rtol=RTOL, atol=ATOL)
    if key.endswith("/sums"):
        return np.allclose(found, ref, rtol=1e-6, atol=ATOL)
    return np.array_equal(found, ref)


def _compare(found: dict, prefix: str):
    with np.load(REFERENCE) as z:
        ref = {k: z[k] for k in z.files if k.startswith(prefix)}
    assert sorted(found) == sorted(ref), sorted(set(found) ^ set(ref))[:5]
    bad = [k for k in ref if not _close(k, found[k], ref[k])]
    assert not bad, (len(bad), bad[:5], [(found[k], ref[k]) for k in bad[:2]])


def test_dataset_unchanged(tmp_path):
    _compare(_fingerprint(_dataset(tmp_path)), "dataset/")


def test_motion_unchanged():
    _compare(_fingerprint(_motions()), "motion/")


def test_fingerprint_sees_a_small_change():
    """A 1e-3 change of one sampled value, or a 1e-4 shift of every unsampled one, is caught."""
    a = np.linspace(0.0, 1.0, 1000, dtype=np.float32)
    ref = _fingerprint({"x": a})
    one, rest = a.copy(), a.copy()
    one[STRIDE] += 1e-3
    rest[np.arange(a.size) % STRIDE != 0] += 1e-4
    for b, caught in ((a, []), (one, ["x/sample", "x/sums"]), (rest, ["x/sums"])):
        fp = _fingerprint({"x": b})
        assert [k for k in sorted(ref) if not _close(k, fp[k], ref[k])] == caught


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    with tempfile.TemporaryDirectory() as d:
        fp = {**_fingerprint(_motions()), **_fingerprint(_dataset(d))}
    np.savez_compressed(REFERENCE, **fp)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes, {len(fp)} entries)")
