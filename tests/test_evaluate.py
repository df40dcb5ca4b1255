"""`evaluate` and `imuhoi eval`: DESIGN 10 keys, protocols, heads, padding / batching, curves.

References: a plain, unpadded `model.run(..., root_override=gt_root)` with numpy metric formulas
(protocol (i) and padding), the same data evaluated one sequence per batch (batching), numpy
(curves). A tiny random-init model (hidden sizes 8) on three short synthetic sequences of
different lengths; the jitted evaluation compiles two shapes, (3, 300) and (1, 150), which the
CLI tests reuse.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imuhoi_jax.model import body, inputs, pipeline as model
from imuhoi_jax import cli
from imuhoi_jax.motion import dataset
from imuhoi_jax.evaluation import evaluate as E
from imuhoi_jax.evaluation import plausibility as P

TOL_CM = 1e-3  # cm: float32 positions ~1 m, padded vs unpadded / batched vs alone agree to ~1e-5 cm
RTOL = 1e-4
DESIGN_KEYS = ("obj_err_cm", "hoi_err_cm", "pos_err_cm", "ang_err_deg", "jitter_km_s3", "trans_err_cm")
TINY = dict(hand_vel_hidden=8, obj_vel_hidden=8, contact_hidden=8, global_hidden=8, poser_hidden=8, foot_hidden=8,
            trunk_hidden=8, fk_hidden=8, gate_hidden=8, hand_vel_layers=1, obj_vel_layers=1, poser_layers=1,
            foot_layers=1, trunk_layers=1, fk_layers=1, fuse_heads=False)  # fmt: skip
CFG = model.ModelConfig(**TINY)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    data_dir = root / "data"
    dataset.build_dataset(data_dir, 0, 0, 3, 0, seed=0, train_duration_s=(2.0, 4.5), progress=False)
    seqs = dataset.load_split(data_dir, "test")
    lengths = [s.n_frames for s in seqs]
    assert len(set(lengths)) == 3 and max(lengths) <= 150, lengths  # different lengths, all padded
    params = model.init_params(jax.random.PRNGKey(0), CFG)
    # batched: one (3, 300) batch; alone: three (1, 150) batches (different padding, too)
    res3 = E.evaluate(params, CFG, seqs, batch_size=3, pad_multiple=300, progress=False, curves=True)
    res1 = E.evaluate(params, CFG, seqs, batch_size=1, pad_multiple=150, progress=False, curves=True)
    return {"root": root, "data": data_dir, "seqs": seqs, "params": params, "res3": res3, "res1": res1}


def _close(a, b, tol=RTOL):
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def test_result_has_every_design_key(setup):
    res, seqs = setup["res3"], setup["seqs"]
    assert res["n_sequences"] == 3
    assert res["n_frames"] == sum(s.n_frames for s in seqs)
    assert set(res["protocols"]) == {"with_root", "without_root"}
    for p in E.PROTOCOLS:
        assert set(res["protocols"][p]) == {"fusion", "fk_only", "imu_only"}
        for h in E.HEADS:
            m = res["protocols"][p][h]
            assert set(E.RESULT_KEYS) <= set(m)
            for k in DESIGN_KEYS:
                assert isinstance(m[k], float) and np.isfinite(m[k]), (p, h, k, m[k])
            assert 0.0 <= m["contact_wrong_hand"] <= 1.0  # DESIGN 13
            bands = m["speed_ratio_bands"]
            assert list(bands) == ["0.3-0.8", "0.8-1.1", "1.1-1.4", "1.4-2.0", "2.0-inf"]
            assert all(set(v) == {"ratio", "frames"} and isinstance(v["frames"], int) for v in bands.values())
            assert bands == {b: {"ratio": v["ratio"] if p == "with_root" else None, "frames": v["frames"]}
                             for b, v in res["protocols"]["with_root"][h]["speed_ratio_bands"].items()}  # fmt: skip
    assert [s["name"] for s in res["per_sequence"]] == [s.name for s in seqs]
    assert [s["n_frames"] for s in res["per_sequence"]] == [s.n_frames for s in seqs]
    json.dumps(res, allow_nan=False)  # NaN already turned into null


def test_body_metrics_are_head_independent(setup):
    for p, by_head in setup["res3"]["protocols"].items():
        for k in ("pos_err_cm", "ang_err_deg", "jitter_km_s3", "trans_err_cm", "contact_f1_left"):
            assert by_head["fusion"][k] == by_head["fk_only"][k] == by_head["imu_only"][k], (p, k)


def test_without_root_trans_err_is_exactly_zero(setup):
    res = setup["res3"]
    for h in E.HEADS:
        assert res["protocols"]["without_root"][h]["trans_err_cm"] == 0.0
        assert res["protocols"]["without_root"][h]["trans_err_1s_cm"] == 0.0
        for s in res["per_sequence"]:
            assert s["protocols"]["without_root"][h]["trans_err_cm"] == 0.0
        # the random model's own root is wrong, so protocol (ii) has a real translation error
        assert res["protocols"]["with_root"][h]["trans_err_cm"] > 1.0


def test_batched_equals_per_sequence(setup):
    """Three sequences in one (3, 300) batch vs one per (1, 150) batch: same numbers."""
    r3, r1 = setup["res3"], setup["res1"]
    for p in E.PROTOCOLS:
        for h in E.HEADS:
            for k in E.RESULT_KEYS:
                assert _close(r3["protocols"][p][h][k], r1["protocols"][p][h][k]), (p, h, k)
                for s3, s1 in zip(r3["per_sequence"], r1["per_sequence"]):
                    assert _close(s3["protocols"][p][h][k], s1["protocols"][p][h][k]), (s3["name"], p, h, k)
            for b, v in r3["protocols"][p][h]["speed_ratio_bands"].items():
                assert v["frames"] == r1["protocols"][p][h]["speed_ratio_bands"][b]["frames"], (p, h, b)
                assert _close(v["ratio"], r1["protocols"][p][h]["speed_ratio_bands"][b]["ratio"]), (p, h, b)
    for h in E.HEADS:
        for k in E.CURVE_KEYS:
            np.testing.assert_allclose(np.array(r3["curves"][h][k], float), np.array(r1["curves"][h][k], float),
                                       rtol=RTOL, atol=TOL_CM)  # fmt: skip


def _np_errors(o, seq, head_field):
    """numpy Obj Err and HOI Err (cm) of one unpadded model output."""
    obj = np.asarray(getattr(o, head_field))
    e_obj = 100 * np.linalg.norm(obj - seq.obj_pos, axis=-1).mean()
    pw, gw = np.asarray(o.joints)[:, [20, 21]], seq.joints[:, [20, 21]]
    d = 100 * np.linalg.norm((obj[:, None] - pw) - (seq.obj_pos[:, None] - gw), axis=-1)
    return e_obj, d[seq.contact].mean()


def test_without_root_reruns_stage3(setup):
    """Protocol (i) = an unpadded model.run with root_override = GT root (Stage III re-run on the
    GT body), not a metric swap: Obj Err changes for the heads that use the wrists."""
    res, seqs, params = setup["res3"], setup["seqs"], setup["params"]
    i = int(np.argmin([s.n_frames for s in seqs]))  # the most padded one
    seq, per = seqs[i], res["per_sequence"][i]["protocols"]
    init = inputs.init_from_ground_truth(seq)
    x = inputs.prepare_inputs(seq, CFG, init)
    run = jax.jit(model.run, static_argnums=1, static_argnames=("head",))
    o = run(params, CFG, x, init, root_override=jnp.asarray(seq.root))
    assert seq.contact.any()
    for head in E.HEADS:
        e_obj, e_hoi = _np_errors(o, seq, E.HEAD_FIELDS[head])
        got = per["without_root"][head]
        assert abs(got["obj_err_cm"] - e_obj) < TOL_CM, (head, got["obj_err_cm"], e_obj)
        assert abs(got["hoi_err_cm"] - e_hoi) < TOL_CM, (head, got["hoi_err_cm"], e_hoi)
    pj, gj = np.asarray(o.joints)[:, :22], seq.joints[:, :22]
    pos = 100 * np.linalg.norm((pj - pj[:, :1]) - (gj - gj[:, :1]), axis=-1).mean()
    assert abs(per["without_root"]["fusion"]["pos_err_cm"] - pos) < TOL_CM
    pooled = res["protocols"]
    for head in ("fusion", "fk_only"):  # the FK branches hang off the wrists, which follow the root
        assert abs(pooled["with_root"][head]["obj_err_cm"] - pooled["without_root"][head]["obj_err_cm"]) > 0.1
    # the IMU branch alone never sees the body: identical under both protocols
    assert _close(pooled["with_root"]["imu_only"]["obj_err_cm"], pooled["without_root"]["imu_only"]["obj_err_cm"])


def test_wrong_hand_and_speed_bands_vs_numpy(setup):
    """contact_wrong_hand and speed_ratio_bands of one padded sequence = numpy formulas on an
    unpadded model.run. The test sequences hardly move, so the ground truth gets a horizontal
    acceleration from rest to ~2.5 m/s (every band; the model does not read it past frame 0); the
    (1, 150) shape of the fixture's res1 is reused."""
    seqs, params = setup["seqs"], setup["params"]
    seq = max(seqs, key=lambda q: q.n_frames)
    t = np.arange(seq.n_frames) / 30.0
    ramp = (0.5 * t**2)[:, None] * np.array([0.8, 0.0, 0.6], np.float32)  # speed = t m/s
    seq = seq.replace(root=seq.root + ramp, joints=seq.joints + ramp[:, None], obj_pos=seq.obj_pos + ramp)
    res = E.evaluate(params, CFG, [seq], batch_size=1, pad_multiple=150, progress=False)
    init = inputs.init_from_ground_truth(seq)
    o = jax.jit(model.run, static_argnums=1)(params, CFG, inputs.prepare_inputs(seq, CFG, init), init)
    prob, gt = np.asarray(o.contact_prob), seq.contact.astype(bool)
    pred = prob > 0.5
    wrong = gt & pred[:, ::-1] & ~pred
    H = 15
    speed = lambda r: np.linalg.norm((r[H:] - r[:-H])[:, [0, 2]], axis=-1) / 0.5  # noqa: E731  frames t >= H
    vp, vg = speed(np.asarray(o.root, np.float64)), speed(np.asarray(seq.root, np.float64))
    edges = (0.3, 0.8, 1.1, 1.4, 2.0, np.inf)
    for entry in (res["protocols"], res["per_sequence"][0]["protocols"]):
        for h in E.HEADS:
            m = entry["with_root"][h]
            assert _close(m["contact_wrong_hand"], wrong.sum() / gt.sum())
            assert _close(m["contact_wrong_hand_left"], wrong[:, 0].sum() / gt[:, 0].sum())
            assert _close(m["contact_wrong_hand_right"], wrong[:, 1].sum() / gt[:, 1].sum())
            for k, (b, v) in enumerate(m["speed_ratio_bands"].items()):
                inb = (vg >= edges[k]) & (vg < edges[k + 1])
                assert inb.sum() > 0 and v["frames"] == inb.sum(), (b, v)
                assert _close(v["ratio"], vp[inb].sum() / vg[inb].sum()), (b, v)
                assert entry["without_root"][h]["speed_ratio_bands"][b] == {"ratio": None, "frames": v["frames"]}
            assert entry["without_root"][h]["contact_wrong_hand"] == m["contact_wrong_hand"]  # Stage I: no root
    # plausibility: the module's check of the unpadded prediction (with root) and of the true root
    # with the predicted joints (without root), the body's own offsets
    offsets = body.default_offsets() if seq.offsets is None else seq.offsets
    joints_rel = np.asarray(o.joints, np.float64) - np.asarray(o.root, np.float64)[:, None]
    for p, root in (("with_root", np.asarray(o.root, np.float64)), ("without_root", np.asarray(seq.root, np.float64))):
        ref = P.check(root, joints_rel + root[:, None], 30.0, offsets)[1]
        got = res["per_sequence"][0]["plausibility"][p]
        assert got["checks"].keys() == ref["checks"].keys()
        for k in ref["checks"]:  # float32 model output vs float64 here: the flags agree
            assert got["checks"][k]["frames"] == ref["checks"][k]["frames"], (p, k)
            assert got["checks"][k]["ranges"] == ref["checks"][k]["ranges"], (p, k)
        assert got["n_implausible"] == ref["n_implausible"] and got["n_frames"] == seq.n_frames
        assert res["plausibility"][p]["n_implausible"] == got["n_implausible"]  # one sequence: pooled = it
    md = E.format_table(res)
    assert "| Wrong hand |" in md and "| Root | 0.3-0.8 m/s | 0.8-1.1 m/s |" in md
    band_rows = [ln for ln in md.splitlines() if ln.startswith("| predicted / true")]
    assert len(band_rows) == 1 and band_rows[0].startswith("| predicted / true, with root |")  # w/o root: null
    assert "| Wrong hand | Implausible (%) |" in md
    for p, label in E.PROTOCOL_LABELS.items():
        share = 100 * res["plausibility"][p]["implausible_share"]
        rows = [ln for ln in md.splitlines() if ln.startswith(f"| {label} |")]
        assert len(rows) == 3 and all(ln.endswith(f"| {share:.1f} |") for ln in rows), (p, rows)


def test_curves(setup):
    res, seqs = setup["res3"], setup["seqs"]
    c = res["curves"]
    T = max(s.n_frames for s in seqs)
    assert c["protocol"] == "with_root"
    np.testing.assert_allclose(c["time_s"], np.arange(T) / 30.0, atol=1e-9)
    np.testing.assert_array_equal(c["n_running"], [(np.array([s.n_frames for s in seqs]) > t).sum() for t in range(T)])
    j = int(np.argmax([s.n_frames for s in seqs]))  # at the last frame only the longest runs
    last = res["per_sequence"][j]["protocols"]["with_root"]
    for h in E.HEADS:
        for k in ("obj_err_cm", "trans_err_cm"):
            assert len(c[h][k]) == T
            assert abs(c[h][k][-1] - last[h][k]) < TOL_CM, (h, k)
        assert c[h]["trans_err_cm"] == c["fusion"]["trans_err_cm"]


def test_cli_eval_weights(setup, capsys):
    from imuhoi_jax.io.checkpoint import save_weights

    root = setup["root"]
    save_weights(root / "w", setup["params"], CFG.to_dict())
    out = root / "out" / "eval.json"
    png = root / "out" / "curves.png"
    rc = cli.main(["eval", "--weights", str(root / "w"), "--data", str(setup["data"]), "--out", str(out),
                   "--batch-size", "3", "--pad-multiple", "300", "--curves", str(png), "--no-progress"])  # fmt: skip
    assert rc == 0
    captured = capsys.readouterr()
    stdout = captured.out
    got = json.loads(out.read_text())
    ref = setup["res3"]
    for k in ("n_sequences", "n_frames", "protocols", "per_sequence", "curves", "plausibility"):
        assert got[k] == ref[k], k  # same weights, data and compiled shape: the same floats
    warned = [ln for ln in captured.err.splitlines() if ln.startswith("imuhoi eval: warning:")]
    for p, label in E.PROTOCOL_LABELS.items():  # a warning line per protocol with implausible frames
        pooled = got["plausibility"][p]
        lines = [ln for ln in warned if f"({label})" in ln]
        assert len(lines) == (pooled["n_implausible"] > 0), (p, warned)
        if lines:
            assert f"{100 * pooled['implausible_share']:.1f} % of predicted frames implausible" in lines[0]
            first = next(s for s in got["per_sequence"] if s["plausibility"][p]["n_implausible"])
            assert f"{first['name']}: {P.describe(first['plausibility'][p])}" in lines[0]
    md = out.with_suffix(".md").read_text()
    assert "| Obj Err (cm) | HOI Err (cm) | Pos Err (cm) | Ang Err (deg) | Jitter (km/s³) | Trans Err (cm) |" in md
    assert "| Contact F1 L | Contact F1 R | Wrong hand |" in md
    rows = [ln for ln in md.splitlines() if ln.startswith("| with root") or ln.startswith("| w/o root")]
    assert len(rows) == 6 and "| Obj Err (cm)" in stdout
    csv_rows = out.with_suffix(".per_sequence.csv").read_text().strip().splitlines()
    assert len(csv_rows) == 1 + 3 * 2 * 3 and csv_rows[0].startswith("name,n_frames,protocol,head,obj_err_cm")
    assert csv_rows[0].endswith("contact_f1_right,contact_wrong_hand,contact_wrong_hand_left,contact_wrong_hand_right")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_cli_eval_config_random_init(setup, tmp_path):
    cfg_file = tmp_path / "model.json"
    cfg_file.write_text(json.dumps({"model": TINY}))
    out = tmp_path / "r.json"
    rc = cli.main(["eval", "--config", str(cfg_file), "--seed", "0", "--data", str(setup["data"]), "--split", "test",
                   "--out", str(out), "--batch-size", "1", "--no-progress"])  # fmt: skip
    assert rc == 0
    got = json.loads(out.read_text())
    assert got["protocols"] == setup["res1"]["protocols"]  # seed 0 = the fixture's parameters
    assert "curves" not in got


def test_bad_input_is_a_clear_error(setup, tmp_path):
    seqs, params = setup["seqs"], setup["params"]
    no_contact = seqs[0].replace(contact=None)
    with pytest.raises(ValueError, match=r"sequence 'test_0000'.*contact"):
        E.evaluate(params, CFG, [no_contact], progress=False)
    with pytest.raises(ValueError, match="fps"):
        E.evaluate(params, CFG, [seqs[0].replace(fps=60.0)], progress=False)
    with pytest.raises(ValueError, match="protocol"):
        E.evaluate(params, CFG, seqs, protocols=("with_gt",), progress=False)
    with pytest.raises(ValueError, match="head"):
        E.evaluate(params, CFG, seqs, heads=("fk",), progress=False)
    with pytest.raises(ValueError, match="at least one sequence"):
        E.evaluate(params, CFG, [], progress=False)
    assert E.normalize_protocols("both") == E.PROTOCOLS
    assert E.normalize_protocols(["without-root"]) == ("without_root",)
    assert E.normalize_heads(["imu-only", "fusion"]) == ("fusion", "imu_only")
    rc = cli.main(["eval", "--config", str(tmp_path / "missing.json"), "--data", str(setup["data"]),
                   "--out", str(tmp_path / "x.json")])  # fmt: skip
    assert rc == 2
    rc = cli.main(["eval", "--config", str(tmp_path / "missing.json"), "--data", str(tmp_path / "nope"),
                   "--out", str(tmp_path / "x.json")])  # fmt: skip
    assert rc == 2


def test_plausibility_of_the_ground_truth_and_the_random_model(setup):
    """The synthetic test sequences' ground truth flags nothing; the random-init model's own root
    (an untrained Stage II integrates nonsense) does flag, so the blocks above are not all zero."""
    for seq in setup["seqs"]:
        _, block = P.check(seq.root, seq.joints, 30.0, seq.offsets)
        assert block["n_implausible"] == 0, (seq.name, P.describe(block))
    res = setup["res3"]
    blocks = [s["plausibility"]["with_root"] for s in res["per_sequence"]]
    assert res["plausibility"]["with_root"] == P.pool(blocks)
    assert res["plausibility"]["with_root"]["n_implausible"] > 0


def test_fill_batch_gives_the_same_results(setup):
    """fill_batch=True pads the 3 sequences to a (4, 300) batch with a masked copy of the last one;
    fill_batch=False with the same batch_size runs (3, 300) (the fixture's res3 program): every
    number, per sequence and pooled, and the plausibility blocks agree."""
    seqs, params = setup["seqs"], setup["params"]
    kw = dict(batch_size=4, pad_multiple=300, progress=False, curves=True)
    filled = E.evaluate(params, CFG, seqs, fill_batch=True, **kw)
    plain = E.evaluate(params, CFG, seqs, fill_batch=False, **kw)
    assert plain == setup["res3"]  # batch_size 4 > 3 sequences without filling: the (3, 300) batch
    assert filled["n_frames"] == plain["n_frames"] and filled["n_sequences"] == 3
    assert filled["plausibility"] == plain["plausibility"]
    for p in E.PROTOCOLS:
        for h in E.HEADS:
            for k in E.RESULT_KEYS:
                assert _close(filled["protocols"][p][h][k], plain["protocols"][p][h][k]), (p, h, k)
                for sf, sp in zip(filled["per_sequence"], plain["per_sequence"]):
                    assert _close(sf["protocols"][p][h][k], sp["protocols"][p][h][k]), (sf["name"], p, h, k)
            assert filled["protocols"][p][h]["speed_ratio_bands"].keys() == plain["protocols"][p][h]["speed_ratio_bands"].keys()
            for b, v in filled["protocols"][p][h]["speed_ratio_bands"].items():
                assert v["frames"] == plain["protocols"][p][h]["speed_ratio_bands"][b]["frames"]
                assert _close(v["ratio"], plain["protocols"][p][h]["speed_ratio_bands"][b]["ratio"])
    for h in E.HEADS:
        for k in E.CURVE_KEYS:
            np.testing.assert_allclose(np.array(filled["curves"][h][k], float), np.array(plain["curves"][h][k], float),
                                       rtol=RTOL, atol=TOL_CM)  # fmt: skip
    np.testing.assert_array_equal(filled["curves"]["n_running"], plain["curves"]["n_running"])
