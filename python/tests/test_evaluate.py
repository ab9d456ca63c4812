"""The T2M evaluator (shapes, masking, loss, data items), the batched seeded generator, and an
`attt2m evaluate` smoke test on a tiny synthetic dataset in the HumanML3D layout."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from attt2m.evaluation import evaluator as ev
from png_helpers import C, per_panel, read_png

D = 263
TINY = ev.EvaluatorConfig(text_hidden=16, movement_hidden=16, movement_latent=16, motion_hidden=16,
                          embed_dim=8, min_motion_length=16, dropout=0.0)


def tiny_model(cfg=TINY):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    return ev.Evaluator(cfg, rng.normal(size=D).astype(np.float32),
                        rng.uniform(0.5, 2.0, size=D).astype(np.float32)).eval()


def test_forward_shapes():
    m = tiny_model()
    t = m.encode_text(torch.randn(3, 7, 384), torch.tensor([7, 2, 5]))
    x = m.encode_motion(torch.randn(3, 40, D), torch.tensor([40, 16, 8]))
    assert t.shape == (3, 8) and x.shape == (3, 8)
    assert m.movement(torch.randn(2, 40, D - 4), torch.tensor([40, 20])).shape == (2, 10, 16)  # /4 in time


def test_paper_sized_preset():
    cfg = ev.EvaluatorConfig.t2m()
    assert (cfg.embed_dim, cfg.motion_hidden, cfg.text_hidden) == (512, 1024, 512)


def test_padding_does_not_change_an_embedding():
    m = tiny_model()
    rng = np.random.default_rng(1)
    short, long_ = rng.normal(size=(16, D)).astype(np.float32), rng.normal(size=(48, D)).astype(np.float32)
    alone = ev.embed_motions(m, [short])
    batched = ev.embed_motions(m, [long_, short])
    np.testing.assert_allclose(batched[1], alone[0], atol=1e-5)
    w_short, w_long = rng.normal(size=(3, 384)).astype(np.float32), rng.normal(size=(9, 384)).astype(np.float32)
    np.testing.assert_allclose(ev.embed_texts(m, [w_long, w_short])[1], ev.embed_texts(m, [w_short])[0], atol=1e-5)


def test_contacts_are_not_seen():
    m = tiny_model()
    x = np.random.default_rng(2).normal(size=(32, D)).astype(np.float32)
    y = x.copy()
    y[:, -4:] = 1.0 - y[:, -4:]
    np.testing.assert_allclose(ev.embed_motions(m, [x]), ev.embed_motions(m, [y]), atol=1e-6)
    y[:, 0] += 1.0
    assert not np.allclose(ev.embed_motions(m, [x]), ev.embed_motions(m, [y]), atol=1e-4)


def test_bad_motion_is_named():
    m = tiny_model()
    with pytest.raises(ValueError, match=r"motion 1: shape \(8, 10\)"):
        ev.embed_motions(m, [np.zeros((8, D), np.float32), np.zeros((8, 10), np.float32)])
    with pytest.raises(ValueError, match="at least 4"):
        ev.embed_motions(m, [np.zeros((3, D), np.float32)])


def test_contrastive_loss_known_values():
    t = torch.tensor([[0.0, 0.0], [3.0, 4.0]])
    m = torch.tensor([[0.0, 1.0], [3.0, 4.0]])
    # positives: d = 1, 0 -> mean d^2 = 0.5; negatives (shift 1): d(t0, m1) = 5 -> (10-5)^2 = 25,
    # d(t1, m0) = sqrt(9+9) -> (10 - 4.243)^2; only the first counts (mask)
    loss, pos, neg = ev.contrastive_loss(t, m, torch.tensor([1.0, 0.0]), margin=10.0, shift=1)
    assert pos.item() == pytest.approx(0.5, abs=1e-5)  # pairwise_distance adds eps = 1e-6
    assert neg.item() == pytest.approx(25.0, abs=1e-4)
    assert loss.item() == pytest.approx(25.5, abs=1e-4)


def test_crop():
    rng = np.random.default_rng(0)
    lengths = {len(ev.crop(np.zeros((199, D)), TINY, rng)) for _ in range(50)}
    assert lengths == {196, 192}   # capped at 196, a multiple of 4, one unit fewer 1/3 of the time
    lengths = {len(ev.crop(np.zeros((61, D)), TINY, rng)) for _ in range(50)}
    assert lengths == {60, 56}
    x = np.arange(61)[:, None] * np.ones((1, D))
    starts = {ev.crop(x, TINY, rng)[0, 0] for _ in range(50)}
    assert starts <= set(range(6)) and len(starts) > 1   # random offsets inside the motion


# ----------------------------------------------------------------------------- generator


def tiny_gla():
    from attt2m.models.config import GLAConfig
    from attt2m.models.gla import GLATransformer

    torch.manual_seed(0)
    cfg = GLAConfig(codebook_size=16, d_model=32, n_head=2, n_layer_local=1, n_layer_global=2, max_codes=12,
                    dropout=0.0)
    return GLATransformer(cfg).eval()


@pytest.mark.parametrize("guidance", [1.0, 3.0])
def test_batched_generator_matches_the_reference_sampler(guidance):
    """TorchGenerator decodes many sequences at once; every sequence must get exactly the codes
    that attt2m.models.sample.sample_tokens gives for it alone (same seed, same logits rule), also with
    classifier-free guidance (the batch gets every caption's empty caption as a second row)."""
    from attt2m.evaluation.evaluate import Settings, TorchGenerator
    from attt2m.models.gla import TorchStepper
    from attt2m.models.sample import sample_tokens

    gpt = tiny_gla()
    with torch.no_grad():
        gpt.head.bias[gpt.cfg.end_id] = 2.5  # end is likely: sequences stop at different steps
    rng = np.random.default_rng(3)
    cache = {f"c{i}": (rng.normal(size=(n, 384)).astype(np.float32), rng.normal(size=384).astype(np.float32))
             for i, n in enumerate([3, 7, 1, 5, 2])}
    s = Settings(min_codes=2, temperature=0.9, top_k=8, guidance=guidance)
    gen = TorchGenerator(gpt, torch.nn.Identity(), np.zeros(D), np.ones(D), cache, s)  # codes only: no decoder
    caps, seeds = list(cache), [11, 2 ** 32 + 5, 7, 123456789, 0]
    got = gen.codes(caps, seeds)
    differs = False
    for c, seed, codes in zip(caps, seeds, got):
        w, sent = cache[c]
        want = sample_tokens(TorchStepper(gpt, w, sent, guided=guidance != 1), seed=seed, end_id=gpt.cfg.end_id,
                             max_codes=gpt.cfg.max_codes, min_codes=2, temperature=0.9, top_k=8, guidance=guidance)
        assert codes == want
        if guidance != 1:
            plain = sample_tokens(TorchStepper(gpt, w, sent), seed=seed, end_id=gpt.cfg.end_id,
                                  max_codes=gpt.cfg.max_codes, min_codes=2, temperature=0.9, top_k=8)
            differs |= plain != codes
    assert any(len(c) != len(got[0]) for c in got), "sequences of different lengths should occur"
    assert guidance == 1 or differs, "guidance should change some sequence"


# ----------------------------------------------------------------------------- smoke test

KINDS = ["walks forward", "waves the right hand", "jumps up", "turns around"]


def write_dataset(root: Path, n_per_split=dict(train=40, val=8, test=36, test_unseen=34)):
    """A tiny HumanML3D-layout folder: each clip a smooth random signal whose frequency and
    channel pattern depend on its caption's action (so captions and motions do correlate)."""
    rng = np.random.default_rng(0)
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    k = 0
    all_feats = []
    for split, n in n_per_split.items():
        names = []
        for i in range(n):
            name = f"{k:06d}"
            k += 1
            kind = i % len(KINDS)
            T = int(rng.integers(24, 80))
            t = np.arange(T)[:, None] / 20.0
            base = np.sin(2 * np.pi * (0.5 + kind) * t + rng.normal(size=(1, D)))
            feats = (base * (1 + kind) * 0.3 + 0.05 * rng.normal(size=(T, D))).astype(np.float32)
            np.save(root / "new_joint_vecs" / f"{name}.npy", feats)
            all_feats.append(feats)
            lines = [f"a person {KINDS[kind]}#a/DET person/NOUN#0.0#0.0",
                     f"someone {KINDS[kind]} slowly#someone/PRON#0.0#0.0"]
            (root / "texts" / f"{name}.txt").write_text("\n".join(lines) + "\n")
            names.append(name)
        (root / f"{split}.txt").write_text("\n".join(names) + "\n")
    x = np.concatenate(all_feats)
    np.save(root / "Mean.npy", x.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (x.std(0) + 1e-3).astype(np.float32))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    pytest.importorskip("attt2m.data.readers", reason="attt2m.data.readers (the dataset reader) is not in the tree yet")
    root = tmp_path_factory.mktemp("hml") / "data"
    write_dataset(root)
    return root


@pytest.fixture(scope="module")
def trained_evaluator(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluator")
    path = ev.train(dataset, out, TINY, ev.EvaluatorTrainConfig(steps=30, batch_size=16, lr=3e-3, log_every=10,
                                                               eval_every=15), progress=False)
    return path


def test_train_evaluator_writes_checkpoint_log_and_plot(trained_evaluator):
    run = trained_evaluator.parent
    assert trained_evaluator.exists()
    recs = [json.loads(line) for line in open(run / "metrics.jsonl")]
    # curves.png: the loss's two curves (matched C0, mismatched C1) left; val top-1 / top-3 right,
    # drawn only when the data has a val split with R-precision (this tiny folder has none)
    img = read_png(run / "curves.png")
    assert img.shape[:2] == (350, 1000)
    (loss0, val0), (loss1, val1) = per_panel(img, C[0], 1, 2)[0], per_panel(img, C[1], 1, 2)[0]
    assert loss0 > 30 and loss1 > 30
    has_val = any("val_top1" in r for r in recs)
    assert (val0 > 10) == has_val and (val1 > 10) == has_val
    assert recs[0]["meta"]["train_items"] == 40
    losses = [r["loss"] for r in recs if "loss" in r]
    assert len(losses) == 3 and all(np.isfinite(losses))
    model, ck = ev.load(trained_evaluator)
    assert model.cfg.embed_dim == 8 and ck["skeleton"] == "t2m"
    with pytest.raises(FileNotFoundError, match="train-evaluator"):
        ev.load(run / "missing.pt")


def test_evaluate_smoke(dataset, trained_evaluator, tmp_path):
    from attt2m.evaluation import evaluate as E

    noise = lambda caps, seeds: [np.random.default_rng(sd).normal(size=(48, D)).astype(np.float32) * 3.0
                                 for sd in seeds]
    s = E.Settings(reps=2, mm_texts=4, mm_samples=10, diversity_pairs=300)
    res = E.run(dataset, trained_evaluator, {}, ["test", "test_unseen"], s, tmp_path / "eval",
                progress=False, generators={"noise": noise})
    saved = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert saved["splits"].keys() == {"test", "test_unseen"}
    for split, n in (("test", 36), ("test_unseen", 34)):
        r = saved["splits"][split]
        assert r["n_items"] == n
        assert any("reps = 2" in d for d in r["deviations"])
        assert any(f"diversity over {n} pairs" in d for d in r["deviations"])
        real, gen = r["rows"]["Real"], r["rows"]["noise"]
        assert 0 <= real["top1"][0] <= real["top2"][0] <= real["top3"][0] <= 1
        assert "multimodality" not in real and gen["multimodality"][0] > 0
        assert real["fid"][0] < gen["fid"][0]   # noise is far from real motion in any embedding
        assert real["fid"][1] >= 0
    md = (tmp_path / "eval" / "results.md").read_text()
    assert "| Real |" in md and "| noise |" in md and "reps = 2 (field: 20)" in md
    assert res["meta"]["settings"]["reps"] == 2
    # a row's numbers do not depend on which other rows are evaluated with it
    quiet = lambda caps, seeds: [np.random.default_rng(sd + 1).normal(size=(40, D)).astype(np.float32)
                                 for sd in seeds]
    more = E.run(dataset, trained_evaluator, {}, ["test"], s, tmp_path / "eval_more", progress=False,
                 generators={"quiet": quiet, "noise": noise})
    assert more["splits"]["test"]["rows"]["noise"] == res["splits"]["test"]["rows"]["noise"]


def test_evaluate_cli_with_trained_checkpoints(dataset, trained_evaluator, tmp_path, capsys):
    """`attt2m train vq|gpt --preset tiny` checkpoints -> `attt2m evaluate run` through the CLI:
    the generator row is produced by the torch checkpoint path with the seeded sampler."""
    from attt2m.evaluation import evaluate as E
    from attt2m.training import cli

    vq, gpt = tmp_path / "vq", tmp_path / "gpt"
    assert cli.main(["vq", "--data", str(dataset), "--out", str(vq), "--preset", "tiny"]) == 0
    assert cli.main(["gpt", "--data", str(dataset), "--vq", str(vq), "--out", str(gpt), "--preset", "tiny"]) == 0
    from attt2m.evaluation.ablation import vq_errors
    from attt2m.data.readers import load_dataset

    t4 = vq_errors(vq, dataset, "test")   # Table 4's measures over the whole test clips
    assert t4["frames"] == sum(len(e.features) // 4 * 4 for e in load_dataset(dataset, "test"))
    assert t4["rec"] > 0 and t4["commit"] > 0 and t4["step"] == 6
    out = tmp_path / "eval"
    args = ["run", "--data", str(dataset), "--evaluator", str(trained_evaluator), "--gpt", f"tiny={gpt}",
            "--splits", "test", "--reps", "2", "--mm-texts", "3", "--mm-samples", "10", "--quiet", "--out", str(out)]
    assert E.main(args) == 0
    printed = capsys.readouterr().out
    assert "test: reduced settings: reps = 2 (field: 20)" in printed and "| tiny |" in printed
    res = json.loads((out / "results.json").read_text())
    row = res["splits"]["test"]["rows"]["tiny"]
    assert set(row) >= {"top1", "top2", "top3", "fid", "mm_dist", "diversity", "multimodality"}
    assert all(np.isfinite(v[0]) for k, v in row.items() if k != "consistency")
    # the same seeds give the same numbers: generation is seeded end to end
    assert E.main(args[:-1] + [str(tmp_path / "eval2")]) == 0
    again = json.loads((tmp_path / "eval2" / "results.json").read_text())["splits"]["test"]["rows"]["tiny"]
    assert again == row
    # the same model exported: a --models row generates through onnxruntime, seeded as well
    from attt2m.export.run import export

    export(vq, gpt, tmp_path / "models", training_data="tiny (test)")
    margs = ["run", "--data", str(dataset), "--evaluator", str(trained_evaluator), "--models", f"exported={tmp_path / 'models'}",
             "--splits", "test", "--reps", "1", "--mm-texts", "0", "--quiet", "--out"]
    assert E.main(margs + [str(tmp_path / "eval3")]) == 0 and E.main(margs + [str(tmp_path / "eval4")]) == 0
    rows = [json.loads((tmp_path / d / "results.json").read_text())["splits"]["test"]["rows"]["exported"]
            for d in ("eval3", "eval4")]
    assert rows[0] == rows[1] and all(np.isfinite(v[0]) for k, v in rows[0].items() if k != "consistency")


def test_caption_consistency_rates(dataset, trained_evaluator, tmp_path, monkeypatch):
    """The consistency pass: check_motion runs on the joints of each motion against its clip's
    labels; the table holds the pass rate per check kind. A stand-in check whose answer is
    written in the labels makes the expected rates exact."""
    import shutil

    from attt2m.evaluation import evaluate as E
    from attt2m.corpus import checks

    root = tmp_path / "data"
    shutil.copytree(dataset, root)
    (root / "labels").mkdir()
    names = (root / "test.txt").read_text().split()
    want = {n: i % 3 == 0 for i, n in enumerate(names)}
    slow = {n: i % 4 == 1 for i, n in enumerate(names)}          # a second check failing on some motions
    for n, ok in want.items():
        (root / "labels" / f"{n}.json").write_text(json.dumps({"ok": ok, "slow": slow[n]}))
    seen = []

    def fake_check(joints, labels):
        assert joints.ndim == 3 and joints.shape[1:] == (22, 3)   # recovered joints, not features
        seen.append(len(joints))
        return {"said": labels["ok"], "moves": not labels["slow"], "all": labels["ok"] and not labels["slow"]}

    monkeypatch.setattr(checks, "check_motion", fake_check)
    s = E.Settings(reps=1, mm_texts=0)
    res = E.run(root, trained_evaluator, {}, ["test"], s, tmp_path / "eval", progress=False)
    c = res["splits"]["test"]["rows"]["Real"]["consistency"]
    rate = np.mean(list(want.values()))
    both = [want[n] and not slow[n] for n in names]
    assert c["rate"] == {"all": pytest.approx(np.mean(both)), "moves": pytest.approx(1 - np.mean(list(slow.values()))),
                         "said": pytest.approx(rate)}
    assert c["n"]["said"] == len(names) == len(seen)
    # "only": the motions whose one failing check is this one (a motion failing both counts for neither)
    only_said = np.mean([not want[n] and not slow[n] for n in names])
    only_moves = np.mean([want[n] and slow[n] for n in names])
    assert c["only_failure"] == {"said": pytest.approx(only_said), "moves": pytest.approx(only_moves)}
    md = (tmp_path / "eval" / "results.md").read_text()
    assert "| Method | moves | said | all |" in md
    assert f"Real: motions failing only this check: said {only_said:.3f}, moves {only_moves:.3f}." in md


def test_results_page_states_agreement(tmp_path):
    """docs/results.md generator: our rows beside the paper's, each claim judged with the 95%
    intervals (overlap = not resolved), plots written."""
    from attt2m.evaluation import results_page as P

    abl = tmp_path / "abl"
    (abl / "eval").mkdir(parents=True)
    (abl / "plan.json").write_text(json.dumps({"data": "data/corpus", "out": str(abl), "vq_steps": 10,
                                               "gpt_steps": 20, "budget_note": "proof run", "runs": {}}))
    row = lambda t3, fid, ci=0.01: {"top1": [t3 - 0.2, ci], "top2": [t3 - 0.1, ci], "top3": [t3, ci],
                                    "fid": [fid, ci], "mm_dist": [3.0, ci], "diversity": [9.0, ci]}
    rows = {"Real": row(0.8, 0.0), "AS1": row(0.3, 5.0), "AS2": row(0.50, 2.0), "AS3": row(0.505, 2.0),
            "AS4": row(0.6, 0.5), "AS5": row(0.7, 1.0)}
    (abl / "eval" / "results.json").write_text(json.dumps({
        "meta": {"created": "now", "evaluator": "e.pt", "evaluator_step": 5},
        "splits": {"test": {"n_items": 64, "deviations": ["reps = 2 (field: 20)"], "rows": rows}}}))
    (abl / "table4.json").write_text(json.dumps({"split": "test", "definition": "defs", "rows": {
        "w/o BPST": {"rec": 0.5, "commit": 0.1}, "w/ BPST": {"rec": 0.4, "commit": 0.2}}}))
    out = tmp_path / "docs" / "results.md"
    assert P.main(["--ablation", str(abl), "--out", str(out)]) == 0
    md = out.read_text()
    lines = {l.split(" | ")[0]: l for l in md.splitlines() if l.startswith("| ")}
    # AS4 has the better FID than AS5 here: the BPST claim disagrees on FID, agrees on R-precision
    assert "agrees on top1, top2, top3; **disagrees** on fid" in lines["| BPST helps: AS4 (no BPST) is worse than AS5"]
    # AS2 vs AS3 R-precision differ by 0.005 < the intervals: not resolved
    assert "not resolved (95% intervals overlap) on top1, top2, top3, fid" in lines["| LA matters more than GA: AS2 is worse than AS3"]
    assert "agrees on top1, top2, top3, fid" in lines["| Removing BPST and GLA (AS1) is worst: AS1 worse than AS5"]
    assert "| AS5 | ✓ | ✓ | ✓ | 0.500 ± 0.010 | 0.600 ± 0.010 | 0.700 ± 0.010 | 1.000 ± 0.010 |" in md
    assert "0.499 ± 0.003" in lines["| AS5"]   # the paper's AS5 top-1 beside ours
    assert "reconstruction: the paper has BPST lower; ours is lower too (agrees)" in md
    assert "commitment: the paper has BPST lower; ours is **not lower (disagrees)**" in md
    assert "reduced budget**: proof run" in md and "reps = 2 (field: 20)" in md
    # ablation.png: ours (top row, a colour per split) and the paper's (bottom row, C3), top-3 and FID
    img = read_png(tmp_path / "docs" / "results" / "ablation.png")
    ours, paper = per_panel(img, C[0], 2, 2), per_panel(img, C[3], 2, 2)
    assert (ours[0] > 200).all() and (ours[1] < 20).all(), ours
    assert (paper[1] > 200).all() and (paper[0] < 20).all(), paper


def test_evaluator_of_another_dataset_is_refused(dataset, trained_evaluator, tmp_path):
    import shutil

    from attt2m.evaluation import evaluate as E

    root = tmp_path / "other"
    shutil.copytree(dataset, root)
    np.save(root / "Mean.npy", np.load(root / "Mean.npy") + 0.5)
    with pytest.raises(ValueError, match="differ from the statistics the evaluator"):
        E.run(root, trained_evaluator, {}, ["test"], E.Settings(reps=1, mm_texts=0), tmp_path / "eval", progress=False)


def test_cli_bad_input_is_one_clear_line(tmp_path, capsys):
    from attt2m.evaluation import evaluate as E

    assert E.main(["run", "--data", str(tmp_path), "--evaluator", str(tmp_path / "none.pt"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("attt2m evaluate: evaluator checkpoint") and "train-evaluator" in err
