"""Model cards: writes ``weights/<name>/README.md`` for every weights folder (issue 32 item 5;
DESIGN section 13), the cards that ``imuhoi weights NAME`` prints.

    .venv/bin/python experiments/model_cards.py            # write every card
    .venv/bin/python experiments/model_cards.py --check    # exit 1 when a card is not what this writes

Reproduces every ``weights/*/README.md``. A card is the Hugging Face model-card layout: YAML front
matter (``license`` from the folder's ``LICENSE``, ``datasets``, ``metrics``, ``tags``, and a
``model-index`` with the fusion head's figures), then the model description, intended use, training
data (``CREDITS.md``, ``dataset.json``, ``config.json``), the training recipe with its commands,
the evaluation tables, the limitations with the measured failure cases, and the citation.

The figures are read, never typed: ``metrics.json`` (what ``experiments/ship_weights.py`` measured
on the standard test sets) and ``experiments/results/physics_report/<name>/<set>.json`` (the
grasp-randomised sets and the Bandai validation walks, ``experiments/physics_report.py``). The prose
per model (description, intended use, recipe, limitations) is in ``experiments/model_cards/<name>.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROSE = ROOT / "experiments" / "model_cards"
PHYSICS = ROOT / "experiments" / "results" / "physics_report"

# first line of a LICENSE -> the Hugging Face license id (lower-case SPDX)
HF_LICENSE = {"MIT License": "mit", "Attribution-NonCommercial 4.0 International": "cc-by-nc-4.0"}

# the standard test sets: (metrics.json key or None for the top level, label, split)
STANDARD = ((None, "synthetic test", "test"), ("real_test", "real test A (CMU subject 06)", "test"),
            ("real_test_b", "real test B (Bandai elderly)", "test"), ("long", "long synthetic (60-120 s)", "long"))  # fmt: skip
# the physics report's sets beyond the standard ones (experiments/make_test_sets.py writes them all)
EXTRA = (("synth-2026-grasp", "synthetic, grasps randomised"), ("real-test-grasp", "real test A, grasps randomised"),
         ("real-test-b-grasp", "real test B, grasps randomised"), ("bandai-val", "Bandai validation walks"))  # fmt: skip

# (column, metrics key, decimals)
COLUMNS = (("Obj Err (cm)", "obj_err_cm", 2), ("HOI Err (cm)", "hoi_err_cm", 2), ("Pos Err (cm)", "pos_err_cm", 2),
           ("Ang Err (deg)", "ang_err_deg", 2), ("Trans Err (cm)", "trans_err_cm", 2),
           ("Trans Err 1 s (cm)", "trans_err_1s_cm", 2), ("Path ratio", "path_ratio", 2),
           ("Jitter (km/s³)", "jitter_km_s3", 2), ("Contact F1 L", "contact_f1_left", 3),
           ("Contact F1 R", "contact_f1_right", 3), ("Wrong hand", "contact_wrong_hand", 3))  # fmt: skip
# the model-index figures: fusion head, per protocol
INDEX_METRICS = {"with_root": ("obj_err_cm", "hoi_err_cm", "pos_err_cm", "ang_err_deg", "trans_err_cm", "contact_f1_left",
                               "contact_f1_right", "contact_wrong_hand"),
                 "without_root": ("obj_err_cm", "hoi_err_cm")}  # fmt: skip
DECIMALS = {k: d for _, k, d in COLUMNS}
PROTOCOL_LABEL = {"with_root": "with root", "without_root": "GT root"}
SECTIONS = ("description", "intended use", "recipe", "limitations")


def para(text: str, bullet: bool = False) -> str:
    """A generated paragraph (or ``- `` bullet) wrapped at 100 columns, as the prose files are."""
    return textwrap.fill(text, 100, initial_indent="- " if bullet else "", subsequent_indent="  " if bullet else "",
                         break_long_words=False, break_on_hyphens=False)  # fmt: skip


def fmt(v, decimals: int) -> str:
    """A figure as the tables write it; ``–`` where the metric is undefined (None: no such frames)."""
    return "–" if v is None else f"{v:.{decimals}f}"


def read_prose(name: str) -> dict[str, str]:
    """``experiments/model_cards/<name>.md`` -> {section: markdown}; sections start with ``# <section>``."""
    f = PROSE / f"{name}.md"
    if not f.is_file():
        raise SystemExit(f"model_cards: no prose for {name} ({f.relative_to(ROOT)} is missing)")
    out, cur = {}, None
    for ln in f.read_text().splitlines():
        if ln.startswith("# "):
            cur = ln[2:].strip().lower()
            if cur not in SECTIONS:
                raise SystemExit(f"model_cards: {f.relative_to(ROOT)}: unknown section {cur!r} (one of {SECTIONS})")
            out[cur] = []
        elif cur is not None:
            out[cur].append(ln)
    missing = [s for s in SECTIONS if s not in out]
    if missing:
        raise SystemExit(f"model_cards: {f.relative_to(ROOT)}: missing sections {missing}")
    return {k: "\n".join(v).strip() for k, v in out.items()}


def license_id(folder: Path) -> str:
    first = (folder / "LICENSE").read_text().splitlines()[0].strip()
    return HF_LICENSE.get(first, "other")


def standard_sets(metrics: dict) -> list[dict]:
    """The evaluated standard sets of a metrics.json: [{key, label, data, split, res}] (res: the eval JSON)."""
    out = []
    for key, label, split in STANDARD:
        res = metrics if key is None else metrics.get(key)
        if not res:
            continue
        data = (metrics if key in (None, "long") else res).get("data", "runs/synth-2026")
        data = data if data.startswith("runs/") else f"runs/{data}"  # v2-real recorded the folder's name only
        out.append({"key": key or "test", "label": label, "data": data, "split": split, "res": res})
    return out


def extra_sets(name: str) -> list[dict]:
    """The physics report's grasp-randomised and Bandai-validation results for ``name`` (if it has them)."""
    out = []
    for set_name, label in EXTRA:
        f = PHYSICS / name / f"{set_name}.json"
        if f.is_file():
            out.append({"key": set_name, "label": label, "data": f"runs/{set_name}",
                        "split": "val" if set_name == "bandai-val" else "test", "res": json.loads(f.read_text())})  # fmt: skip
    return out


def _set_cell(s: dict) -> str:
    return f"{s['label']}, `{s['data']}`" + (f" split `{s['split']}`" if s["split"] != "test" else "")


def fusion_table(sets: list[dict]) -> str:
    """One row per set and protocol: the fusion head's figures (``COLUMNS``)."""
    head = "| Set | Sequences / frames | Root | " + " | ".join(c for c, _, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (3 + len(COLUMNS))]
    for s in sets:
        for proto in ("with_root", "without_root"):
            f = s["res"]["protocols"].get(proto, {}).get("fusion")
            if f is None:
                continue
            cells = [fmt(f.get(k), d) for _, k, d in COLUMNS]
            lines.append(f"| {_set_cell(s)} | {s['res']['n_sequences']} / {s['res']['n_frames']} | "
                         f"{PROTOCOL_LABEL[proto]} | " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def heads_table(sets: list[dict]) -> str:
    """Obj Err of the three heads under the ground-truth root, and fusion over the better single head."""
    lines = ["| Set | Fusion (cm) | FK only (cm) | IMU only (cm) | fusion / better single head |", "|---|---|---|---|---|"]
    for s in sets:
        p = s["res"]["protocols"].get("without_root")
        if not p or not all(h in p for h in ("fusion", "fk_only", "imu_only")):
            continue
        fu, fk, im = (p[h]["obj_err_cm"] for h in ("fusion", "fk_only", "imu_only"))
        lines.append(f"| {_set_cell(s)} | {fu:.2f} | {fk:.2f} | {im:.2f} | {fu / min(fk, im):.2f}x |")
    return "\n".join(lines)


def content_table(res_b: dict) -> str:
    """Real test B per content (fusion, with root): where the contact head and the root fail."""
    cols = (("Obj Err (cm)", "obj_err_cm", 2), ("Trans Err (cm)", "trans_err_cm", 2), ("Path ratio", "path_ratio", 2),
            ("Contact F1 L", "contact_f1_left", 2), ("Contact F1 R", "contact_f1_right", 2),
            ("Wrong hand", "contact_wrong_hand", 2))  # fmt: skip
    lines = ["| Content | Sequences / frames | " + " | ".join(c for c, _, _ in cols) + " |", "|" + "---|" * (2 + len(cols))]
    for content, r in sorted(res_b["by_content"].items()):
        lines.append(f"| {content} | {r['n_sequences']} / {r['n_frames']} | "
                     + " | ".join(fmt(r.get(k), d) for _, k, d in cols) + " |")  # fmt: skip
    return "\n".join(lines)


def speed_bands(sets: list[dict]) -> str:
    """Predicted over true root speed per true-speed band (fusion, with root)."""
    bands = None
    lines = []
    for s in sets:
        f = s["res"]["protocols"].get("with_root", {}).get("fusion", {})
        sb = f.get("speed_ratio_bands")
        if not sb:
            continue
        bands = bands or list(sb)
        cells = [(fmt(sb[b].get("ratio"), 2) + f" ({sb[b].get('frames', 0)})") for b in bands]
        lines.append(f"| {_set_cell(s)} | " + " | ".join(cells) + " |")
    if not lines:
        return ""
    return "\n".join([f"| Set | {' | '.join(b + ' m/s' for b in bands)} |", "|" + "---|" * (1 + len(bands)), *lines])


def measured_failures(sets: list[dict], extra: list[dict], grasp_trained: bool) -> list[str]:
    """Bullets of the measured failure cases, each figure read from the tables above (``grasp_trained``:
    the training config randomised grasps)."""
    out = []
    grasp = [s for s in extra if s["key"].endswith("-grasp")]
    if grasp:
        f1 = [s["res"]["protocols"]["with_root"]["fusion"][k] for s in grasp for k in ("contact_f1_left", "contact_f1_right")]
        wh = [s["res"]["protocols"]["with_root"]["fusion"]["contact_wrong_hand"] for s in grasp]
        ob = [s["res"]["protocols"]["with_root"]["fusion"]["obj_err_cm"] for s in grasp]
        seen = "some in its training data" if grasp_trained else "none in its training data"
        out.append(f"**Randomised grasps** (object IMU strapped on in any orientation, the object taken anywhere "
                   f"on its surface, pick-ups at any wrist speed; {seen}): contact F1 {min(f1):.3f}-{max(f1):.3f}, "
                   f"the wrong hand {100 * min(wh):.0f}-{100 * max(wh):.0f} % of the contact frames, Obj Err with "
                   f"root {min(ob):.2f}-{max(ob):.2f} cm on the {len(grasp)} grasp-randomised sets.")  # fmt: skip
    b = next((s for s in sets if s["key"] == "real_test_b"), None)
    if b and b["res"].get("by_content"):
        bc = {c: r for c, r in b["res"]["by_content"].items() if r.get("contact_wrong_hand") is not None}
        if bc:
            worst = max(bc, key=lambda c: bc[c]["contact_wrong_hand"])
            out.append(f"**Wrong hand on real test B**: worst content `{worst}`, "
                       f"{100 * bc[worst]['contact_wrong_hand']:.0f} % of its contact frames on the wrong hand "
                       "(table per content above).")  # fmt: skip
    for s in [*sets, *extra]:
        if s["key"] == "long" or s["key"].endswith("-grasp"):  # a grasp set's root is its standard set's
            continue
        pr = s["res"]["protocols"].get("with_root", {}).get("fusion", {}).get("path_ratio")
        if pr is not None and abs(pr - 1.0) >= 0.05:
            out.append(f"**Root distance** on {s['label']} (`{s['data']}`): the predicted root covers {pr:.2f} of the "
                       f"true path (Trans Err {s['res']['protocols']['with_root']['fusion']['trans_err_cm']:.2f} cm).")  # fmt: skip
    lng = next((s for s in sets if s["key"] == "long"), None)
    if lng:
        p = lng["res"]["protocols"]["with_root"]
        out.append(f"**Long recordings drift**: on the 60-120 s synthetic sequences the fused Obj Err is "
                   f"{p['fusion']['obj_err_cm']:.2f} cm and Trans Err {p['fusion']['trans_err_cm']:.2f} cm"
                   + (f"; the IMU-only head drifts to {p['imu_only']['obj_err_cm']:.2f} cm" if "imu_only" in p else "")
                   + " (`curves.png`).")  # fmt: skip
    return out


def training_section(folder: Path) -> str:
    from imuhoi_jax.io import shipped

    cfg = json.loads((folder / "config.json").read_text())
    tr = cfg.get("train", {})
    ds = json.loads((folder / "dataset.json").read_text()).get("training", {})
    n = ds.get("n_sequences", {})
    about = shipped.training_data(folder)
    lines = [para(about[:1].upper() + about[1:]), "",
             para(f"Training set as recorded in `dataset.json`: `{ds.get('name', '?')}`, seed {ds.get('seed', '?')}, "
                  f"{n.get('train', '?')} training and {n.get('val', '?')} validation sequences at {ds.get('fps', '?')} "
                  f"fps, sha256 `{ds.get('sha256', '?')}`. Credits and the data's terms: `CREDITS.md`."), ""]  # fmt: skip
    syn = tr.get("synth") or {}
    if syn:
        libs = ", ".join(f"`{x}`" for x in syn.get("libraries", [])) or "none (procedural only)"
        lines += [para(f"Generated by the training config's `synth` table: {syn.get('n_train')} training / "
                       f"{syn.get('n_val')} validation sequences, seed {syn.get('seed')}, real-motion share "
                       f"{syn.get('real_share', 0)}, motion libraries {libs}."), ""]  # fmt: skip
    stages = tr.get("stages", {})
    if stages:
        lines += ["| Stage | Steps | Learning rate | Trained |", "|---|---|---|---|"]
        for k, st in stages.items():
            only = ", ".join(f"`{x}`" for x in st.get("train_only", [])) or "all of the stage"
            lines.append(f"| {k} | {st.get('steps')} | {st.get('lr')} | {only} |")
        start = ", ".join(sorted({f"`{v}`" for v in (tr.get("init_from") or {}).values()}))
        lines += ["", para(f"Windows of {tr.get('window')} frames, batch {tr.get('batch_size')}, seed {tr.get('seed')}"
                           + (f", warm-started from {start}" if start else "")
                           + ". The whole training config is `config.json` beside this card.")]  # fmt: skip
    return "\n".join(lines)


def front_matter(name: str, folder: Path, sets: list[dict], extra: list[dict]) -> str:
    """YAML front matter, block style (what the Hugging Face hub reads)."""
    text = (folder / "CREDITS.md").read_text()
    datasets = ["imuhoi-synth"]
    if "mocap.cs.cmu.edu" in text:
        datasets.append("cmu-mocap")
    if "Bandai" in text:
        datasets.append("bandai-namco-research-motiondataset-2")
    y = [f"license: {license_id(folder)}", "library_name: imuhoi-jax", "tags:"]
    y += [f"- {t}" for t in ("imu", "inertial-motion-capture", "human-object-interaction", "pose-estimation",
                             "motion-capture", "jax", "flax")]  # fmt: skip
    y += ["datasets:", *[f"- {d}" for d in datasets], "metrics:", *[f"- {m}" for m in INDEX_METRICS["with_root"]]]
    y += ["model-index:", f"- name: {name}", "  results:"]
    for st in sets:
        if st["key"] == "long":
            continue
        y += ["  - task:", "      type: human-object-interaction-capture",
              "      name: body pose, root and object trajectory from 6 body IMUs and 1 object IMU",
              "    dataset:", f"      type: {st['data']}", f"      name: {st['label']}", f"      split: {st['split']}",
              "    metrics:"]  # fmt: skip
        for proto, keys in INDEX_METRICS.items():
            f = st["res"]["protocols"].get(proto, {}).get("fusion") or {}
            for k in keys:
                if f.get(k) is not None:
                    y += [f"    - type: {k}", f"      name: {k}, fusion, {PROTOCOL_LABEL[proto]}",
                          f"      config: {proto}", f"      value: {round(f[k], DECIMALS[k])}"]  # fmt: skip
    return "---\n" + "\n".join(y) + "\n---"


CITATION = """If you use these weights, cite the method and this implementation:

```bibtex
@inproceedings{lin2026imuhoi,
  title     = {{IMU-HOI}: A Symbiotic Framework for Coherent Human-Object Interaction and Motion
               Capture via Contact-Conscious Inertial Fusion},
  author    = {Lin, Lizhou and Xia, Songpengcheng and Lai, Zengyuan and Sun, Lan and Yang, Jiarui and Pei, Ling},
  booktitle = {IEEE/CVF Conference on Computer Vision and Pattern Recognition (CVPR)},
  year      = {2026}
}
@software{imuhoi_jax,
  title  = {imuhoi-jax: a {JAX}/{Flax} implementation of {IMU-HOI}},
  author = {{the imuhoi-jax authors}},
  year   = {2026},
  note   = {weights: {NAME}}
}
```

The motion data carries its own credit lines (`CREDITS.md` beside this card)."""


def card(name: str, folder: Path) -> str:
    """The model card of weights folder ``folder`` (markdown with YAML front matter)."""
    prose = read_prose(name)
    metrics = json.loads((folder / "metrics.json").read_text())
    sets, extra = standard_sets(metrics), extra_sets(name)
    evals = [f"imuhoi eval --weights {name} --data {s['data']} --split {s['split']} --out {s['key']}.json"
             + (" --protocol with-root" if s["key"] == "long" else "") for s in sets]  # fmt: skip
    parts = [front_matter(name, folder, sets, extra), "", f"# {name}", "", prose["description"], "",
             "## Intended use", "", prose["intended use"], "",
             "## Training data", "", training_section(folder), "",
             "## Training recipe", "", prose["recipe"], "",
             "## Evaluation", "",
             para("Frame-weighted means over each test set (metric definitions: docs/metrics.md). *with root*: the "
                  "model's own root translation; *GT root*: the ground-truth root drives the body and Stage III. "
                  "Fusion head. *–*: not measured by that release's evaluation, or no frames to measure on. "
                  "Measured by `experiments/ship_weights.py` (the recipe's last step; `metrics.json`, `metrics*.md`, "
                  "`comparison.md` beside this card); one set at a time (the sets: "
                  "`.venv/bin/python experiments/make_test_sets.py`):"), "",
             "```bash", *evals, "```", "",
             fusion_table(sets), "",
             "The three object heads under the ground-truth root (Obj Err):", "", heads_table(sets), ""]  # fmt: skip
    sb = speed_bands(sets)
    if sb:
        parts += [para("Root speed, predicted over true, per true-speed band on 0.5 s hops (fusion, with root; "
                       "frames in parentheses):"), "", sb, ""]  # fmt: skip
    b = next((s for s in sets if s["key"] == "real_test_b"), None)
    if b and b["res"].get("by_content"):
        parts += ["Real test B per content (fusion, with root):", "", content_table(b["res"]), ""]
    if extra:
        parts += ["### Randomised grasps and the Bandai validation walks", "",
                  para("The grasp-randomised sets (`experiments/make_test_sets.py`, same seeds as the standard ones) "
                       "and the Bandai validation walks, from `experiments/results/physics_report/README.md`, which "
                       "names its command (`experiments/physics_report.py`):"), "",
                  fusion_table(extra), "", heads_table(extra), ""]  # fmt: skip
    compose = json.loads((folder / "config.json").read_text()).get("train", {}).get("synth", {}).get("compose", {})
    measured = measured_failures(sets, extra, bool(compose.get("grasp_random")))
    if measured:
        measured = ["Measured failure cases (figures from the tables above):", "", *[para(x, bullet=True) for x in measured], "",
                    "Known from the project's diagnoses:", ""]  # fmt: skip
    parts += ["## Limitations", "", *measured, prose["limitations"], "",
              "## Citation", "", CITATION.replace("{NAME}", name), ""]  # fmt: skip
    return "\n".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights-dir", default=str(ROOT / "weights"), help="the folder of the weights folders")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 when a card is not up to date")
    a = ap.parse_args(argv)
    stale = []
    for folder in sorted(p for p in Path(a.weights_dir).iterdir() if (p / "config.json").is_file()):
        text = card(folder.name, folder)
        out = folder / "README.md"
        if a.check:
            if not out.is_file() or out.read_text() != text:
                stale.append(str(out))
            continue
        out.write_text(text)
        print(f"wrote {out} ({len(text.splitlines())} lines)")
    if stale:
        print("model_cards: not up to date (run experiments/model_cards.py): " + ", ".join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
