"""The evaluation sets of the shipped weights (README "What the shipped models do").

    .venv/bin/python experiments/make_test_sets.py

- ``runs/synth-2026``: the synthetic test split, `imuhoi synth --out runs/synth-2026 --n-train 0
  --n-val 0 --n-test 40 --n-long 4 --seed 2026` (40 test + 4 long sequences);
- ``runs/real-test``: real test A, 40 crops of CMU subject 06 with composed HOI
  (``realmotion.build_mixed_dataset(..., real_share=1.0, seed=7)``);
- ``runs/real-test-b``: real test B, 60 crops of the Bandai ``elderly`` clips (never trained on)
  with composed HOI, from ``experiments/motion/bandai`` (CC BY-NC 4.0);
- ``runs/bandai-val``: a diagnosis set, 40 crops of the Bandai validation clips (seed 7; never
  trained on, the styles of the training clips), for ``experiments/diagnose_root.py --split val``.

All with the realistic test-time sensor noise (``imu.NoiseConfig.preset("default")``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imuhoi_jax import imu, realmotion  # noqa: E402


def main() -> int:
    runs = ROOT / "runs"
    nz = imu.NoiseConfig.preset("default")
    if not (runs / "synth-2026" / "manifest.json").exists():
        subprocess.run([sys.executable, "-m", "imuhoi_jax.cli", "synth", "--out", str(runs / "synth-2026"),
                        "--n-train", "0", "--n-val", "0", "--n-test", "40", "--n-long", "4", "--seed", "2026"],
                       check=True)
    if not (runs / "real-test" / "manifest.json").exists():
        realmotion.build_mixed_dataset(runs / "real-test", 0, 0, 40, 0, seed=7, real_share=1.0, noise=nz)
    if not (runs / "real-test-b" / "manifest.json").exists():
        realmotion.build_mixed_dataset(runs / "real-test-b", 0, 0, 60, 0, seed=7, real_share=1.0, noise=nz,
                                       libraries=[ROOT / "experiments" / "motion" / "bandai"],
                                       name="imuhoi-real-test-b")
    if not (runs / "bandai-val" / "manifest.json").exists():
        realmotion.build_mixed_dataset(runs / "bandai-val", 0, 40, 0, 0, seed=7, real_share=1.0, noise=nz,
                                       libraries=[ROOT / "experiments" / "motion" / "bandai"],
                                       name="imuhoi-bandai-val")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
