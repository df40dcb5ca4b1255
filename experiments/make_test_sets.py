"""The evaluation sets of the shipped weights (README "What the shipped models do").

Reproduces: the evaluation sets under ``runs/`` behind every metrics table: weights/*/metrics*.md,
comparison.md and README.md (the model cards), experiments/results/physics_report/.

    .venv/bin/python experiments/make_test_sets.py

- ``runs/synth-2026``: the synthetic test split, `imuhoi synth --out runs/synth-2026 --n-train 0
  --n-val 0 --n-test 40 --n-long 4 --seed 2026` (40 test + 4 long sequences);
- ``runs/real-test``: real test A, 40 crops of CMU subject 06 with composed HOI
  (``realmotion.build_mixed_dataset(..., real_share=1.0, seed=7)``);
- ``runs/real-test-b``: real test B, 60 crops of the Bandai ``elderly`` clips (never trained on)
  with composed HOI, from ``experiments/motion/bandai`` (CC BY-NC 4.0);
- ``runs/bandai-val``: a diagnosis set, 40 crops of the Bandai validation clips (seed 7; never
  trained on, the styles of the training clips), for ``experiments/diagnose_root.py --split val``;
- ``runs/synth-2026-grasp``, ``runs/real-test-grasp``, ``runs/real-test-b-grasp``: the first three
  with every grasp randomised (``grasp_random=1``: the object IMU strapped on in a random
  orientation, the object taken anywhere on its surface, pick-ups at any wrist speed up to
  1.5 m/s; docs/real-motion.md), same seeds, sizes and noise (DESIGN section 13).

All with the realistic test-time sensor noise (``imu.NoiseConfig.preset("default")``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imuhoi_jax.motion import imu, realmotion  # noqa: E402
from imuhoi_jax.motion.compose import ComposeConfig  # noqa: E402

BANDAI = ROOT / "experiments" / "motion" / "bandai"


def main() -> int:
    runs = ROOT / "runs"
    nz = imu.NoiseConfig.preset("default")
    for out, grasp in (("synth-2026", []), ("synth-2026-grasp", ["--grasp-random", "1"])):
        if not (runs / out / "manifest.json").exists():
            subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "synth", "--out", str(runs / out), "--n-train", "0",
                            "--n-val", "0", "--n-test", "40", "--n-long", "4", "--seed", "2026", *grasp], check=True)
    for suffix, cc in (("", None), ("-grasp", ComposeConfig(grasp_random=1.0))):
        a, b = runs / f"real-test{suffix}", runs / f"real-test-b{suffix}"
        if not (a / "manifest.json").exists():
            name = "imuhoi-mixed" if cc is None else "imuhoi-real-test-grasp"
            _report(a, realmotion.build_mixed_dataset(a, 0, 0, 40, 0, seed=7, real_share=1.0, noise=nz,
                                                      compose_config=cc, name=name))
        if not (b / "manifest.json").exists():
            _report(b, realmotion.build_mixed_dataset(b, 0, 0, 60, 0, seed=7, real_share=1.0, noise=nz,
                                                      compose_config=cc, libraries=[BANDAI],
                                                      name=f"imuhoi-real-test-b{suffix}"))
    val = runs / "bandai-val"
    if not (val / "manifest.json").exists():
        _report(val, realmotion.build_mixed_dataset(val, 0, 40, 0, 0, seed=7, real_share=1.0, noise=nz,
                                                    libraries=[BANDAI], name="imuhoi-bandai-val"))
    return 0


def _report(out, m):
    print(f"wrote {out}: {len(m['sequences'])} sequences, {m['n_frames']} frames in {m['build_seconds']:.1f} s")


if __name__ == "__main__":
    raise SystemExit(main())
