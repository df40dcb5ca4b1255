"""How long the walks of a real-motion library step, per split and style (the figures behind the
``stride`` augmentation, docs/real-motion.md):

Reproduces: the stride and thigh / shank pitch figures of docs/results.md "v3", docs/real-motion.md
and experiments/results/v3_round2_stride/README.md.

    .venv/bin/python experiments/library_strides.py --library experiments/motion/bandai --style elderly

For the clips whose name contains ``walk`` (turns left out): the stride, the 95th percentile of
the horizontal distance between the feet, and the speed, the root's horizontal path on 0.5 s hops
over the clip's duration, both in leg lengths (thigh + shank) of the clip's body; the thighs' and the
shanks' mean forward pitch in the pelvis frame and the thighs' swing against the shanks' (std of
the pitch angle, thigh over shank); means over clips and both legs, split by whether the name contains
``--style``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from diagnose_root import path, pitch_deg, stride  # noqa: E402


def walk_stats(c) -> tuple[float, float, float, float, float]:
    """-> (stride, speed, thigh pitch, shank pitch, thigh / shank swing) of one clip: leg lengths,
    leg lengths / s, degrees, degrees, ratio."""
    g, j = c.joints()
    leg = float(np.linalg.norm(c.offsets[[4, 7]], axis=-1).sum())
    thighs = [pitch_deg(g[:, 0], j[:, knee] - j[:, hip]) for hip, knee in ((1, 4), (2, 5))]
    shanks = [pitch_deg(g[:, 0], j[:, ankle] - j[:, knee]) for knee, ankle in ((4, 7), (5, 8))]
    swing = np.mean([np.std(t) / np.std(s) for t, s in zip(thighs, shanks)])
    return (stride(j) / leg, path(c.root, c.fps, hop=round(c.fps / 2)) / (c.n_frames / c.fps) / leg,
            float(np.mean(thighs)), float(np.mean(shanks)), float(swing))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--library", default=None, help="a library folder (default: the shipped CMU library)")
    ap.add_argument("--style", default="elderly", help="clips whose name contains this are reported apart")
    a = ap.parse_args(argv)
    from imuhoi_jax.motion import realmotion

    for split in ("train", "val", "test"):
        clips = realmotion.load_libraries([a.library] if a.library else None, split)
        walks = [c for c in clips if "walk" in c.name and "turn" not in c.name]
        for label, group in ((a.style, [c for c in walks if a.style in c.name]),
                             (f"not {a.style}", [c for c in walks if a.style not in c.name])):
            if group:
                s = np.array([walk_stats(c) for c in group])
                print(f"{split:5s} {label:14s} {len(group):3d} walks: stride {s[:, 0].mean():.3f} leg lengths, "
                      f"speed {s[:, 1].mean():.3f} leg lengths/s, thigh pitch {s[:, 2].mean():.1f} deg, "
                      f"shank pitch {s[:, 3].mean():.1f} deg, thigh / shank swing {s[:, 4].mean():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
