"""attt2m.training.recipe: the shipped chain as data (recipes/shipped.toml; the first shipped model's,
recipes/first.toml), run step by step."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from attt2m.models.config import preset
from attt2m.training import recipe as R
from attt2m.training.cli import apply_overrides
from train_helpers import write_dataset

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "recipes" / "shipped.toml"
FIRST = REPO / "recipes" / "first.toml"


@pytest.mark.parametrize("path", [SHIPPED, FIRST], ids=["shipped", "first"])
def test_recipe_is_a_valid_chain(path):
    """Every --set names a field of its stage's config; every run a step reads (vq, init, teacher,
    generator, round_fp16, evaluate / export / weights pack paths) is written (trained or restored
    from the repository) by an earlier step."""
    rec = R.load_recipe(path)
    values = R.Values(data="D", run="RUN", threads="1", models="M", temperature="0.7", weights="W", dry_run=True)
    written: set[str] = set()
    for s in rec["step"]:
        if "train" in s:
            for k in ("vq", "init"):
                if k in s:
                    assert s[k] in written, f"{s['name']}: {k} {s[k]} is not written before"
            sets = [f"{k}={R.fill(R.set_value(v), values)}" for k, v in s.get("set", {}).items()]
            apply_overrides(preset(s["train"], s.get("preset", "cpu")), sets)       # raises on an unknown field
            for k in ("teacher", "generator"):
                if k in s.get("set", {}):
                    assert R.fill(s["set"][k], values).removeprefix("RUN/") in written
            written.add(s["out"])
        elif "round_fp16" in s:
            assert set(s["round_fp16"]) <= written, s["name"]
        elif s["command"][:2] == ["weights", "restore"]:
            written.add(R.fill(s["command"][3], values).removeprefix("RUN/"))
        else:
            for a in s["command"]:
                a = R.fill(a, values)
                if a.startswith("RUN/") and not a.startswith("RUN/eval"):
                    assert a.split("/")[1] in written | {"evaluator"}, (s["name"], a)
            if s["command"][:2] == ["evaluate", "train-evaluator"]:
                written.add("evaluator")
    assert written >= {"vq", "gpt", "gpt_distill", "vq_gen"}
    plan = R.plan(rec, values)
    assert plan[-1][2][:3] == ["-m", "attt2m.cli", "export"] and "M" in plan[-1][2]
    gpt_distill = next(argv for name, _, argv in plan if "--out" in argv and argv[argv.index("--out") + 1] == "RUN/gpt_distill")
    assert ["--init", "RUN/gpt_cfg"] == gpt_distill[gpt_distill.index("--init"):gpt_distill.index("--init") + 2]
    assert "teacher=RUN/gpt_cfg" in gpt_distill and "n_layer_global=2" in gpt_distill


def test_a_recipe_runs_skips_and_goes_on_where_it_stopped(tmp_path, capsys):
    data = write_dataset(tmp_path / "data")
    rec = tmp_path / "tiny.toml"
    rec.write_text('''name = "tiny"
[[step]]
name = "vq"
train = "vq"
out = "vq"
preset = "tiny"
set = { steps = 2 }
[[step]]
name = "gpt"
train = "gpt"
out = "gpt"
vq = "vq"
preset = "tiny"
set = { steps = 2, d_model = 16 }
[[step]]
name = "fp16"
round_fp16 = ["gpt"]
[[step]]
name = "marker"
command = ["text-cache", "{data}"]
unless = "{data}/cache/text_minilm.npz"
''')
    out = tmp_path / "runs"
    assert R.main(["run", str(rec), "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "4/4 marker: skipped" in err                      # the gpt step built the text cache
    gpt = torch.load(out / "gpt" / "ckpt.pt", weights_only=False)
    assert gpt["step"] == 2 and gpt["config"]["model"]["d_model"] == 16
    assert all(v.dtype == torch.float32 for v in gpt["model"].values() if v.is_floating_point())
    assert all(torch.equal(v, v.half().float()) for k, v in gpt["model"].items() if v.is_floating_point() and v.ndim == 2)
    before = (out / "vq" / "ckpt.pt").stat().st_mtime_ns
    assert R.main(["run", str(rec), "--data", str(data), "--out", str(out)]) == 0      # again: nothing to train
    assert torch.load(out / "vq" / "ckpt.pt", weights_only=False)["step"] == 2
    assert [json.loads(l)["step"] for l in (out / "vq" / "metrics.jsonl").read_text().splitlines()][-1] == 2
    assert (out / "vq" / "ckpt.pt").stat().st_mtime_ns == before                   # not trained or saved again
    again = torch.load(out / "gpt" / "ckpt.pt", weights_only=False)                 # rounded again: the same
    assert again["step"] == 2 and all(torch.equal(v, again["model"][k]) for k, v in gpt["model"].items())


def test_bad_recipes_are_refused_with_the_step_named(tmp_path):
    cases = {'[[step]]\nname = "x"\n': "needs exactly one of",
             '[[step]]\nname = "x"\ntrain = "vq"\n': "a train step needs",
             '[[step]]\nname = "x"\ntrain = "vq"\nout = "vq"\nsteps = 3\n': "not ['steps']",
             'name = "x"\n': "no [[step]]",
             '[[step\n': "not valid TOML"}
    for text, msg in cases.items():
        p = tmp_path / "r.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
            R.load_recipe(p)
    with pytest.raises(FileNotFoundError, match="recipe .* not found"):
        R.load_recipe(tmp_path / "none.toml")
    p = tmp_path / "r.toml"
    p.write_text('[[step]]\nname = "x"\ncommand = ["export", "--out", "{nope}"]\n')
    with pytest.raises(ValueError, match=r"unknown name \{nope\}"):
        R.main(["run", str(p), "--dry-run"])


def test_a_failed_step_stops_the_recipe_with_its_exit_code(tmp_path, capsys):
    p = tmp_path / "r.toml"
    p.write_text('[[step]]\nname = "bad"\ncommand = ["train", "vq", "--data", "{run}/missing", "--out", "{run}/vq"]\n'
                 '[[step]]\nname = "never"\ncommand = ["text-cache", "{run}/missing"]\n')
    assert R.main(["run", str(p), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "step 1 (bad) failed with exit code 2" in err and "never" not in err


def test_shipped_recipe_packs_every_stage_it_trains_and_restores_it_first():
    """recipes/shipped.toml: each train step's --set names a config field; its run is restored from
    {weights} before it trains and packed there after it (rounded to fp16 first, so exactly; alone or
    sharing another packed file's tensors, --like)."""
    rec = R.load_recipe(SHIPPED)
    values = R.Values(data="D", run="RUN", threads="1", models="M", temperature="0.7", weights="W", dry_run=True)
    steps = rec["step"]
    for i, s in enumerate(steps):
        if "train" not in s:
            continue
        apply_overrides(preset(s["train"], s.get("preset", "cpu")), [f"{k}={R.set_value(v)}" for k, v in s.get("set", {}).items()])
        before = [R.step_argv(t, values) for t in steps[:i]]
        after = [R.step_argv(t, values) for t in steps[i + 1:]]
        run = f"RUN/{s['out']}"
        assert ["-m", "attt2m.cli", "weights", "restore", f"W/{s['out']}.pt", run, "--missing-ok"] in before, s["name"]
        pack = ["-m", "attt2m.cli", "weights", "pack", run, f"W/{s['out']}.pt"]
        packed = [k for k, a in enumerate(after) if a[:6] == pack and (a[6:] == [] or a[6:7] == ["--like"])]
        rounded = [k for k, a in enumerate(after) if a[:2] == ["-m", "attt2m.export.round_fp16"] and run in a]
        assert packed and rounded and rounded[0] < packed[0], s["name"]


def test_steps_scale_set_and_until_shape_a_longer_chain(capsys):
    """`recipe run --steps-scale 2 --set batch_size=160 --until NAME`: every train step twice as long
    (its own steps or its preset's; decoder-only stages keep steps 0), the --set after the step's own,
    and nothing after NAME."""
    last = "gpt_distill into the repository"
    assert R.main(["run", str(SHIPPED), "--data", "D", "--out", "RUN", "--weights", "W", "--dry-run",
                   "--steps-scale", "2", "--set", "batch_size=160", "--until", last]) == 0
    argvs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    train = {}
    for a in argvs:
        if a[:3] == ["-m", "attt2m.cli", "train"]:
            sets = dict(a[i + 1].split("=", 1) for i, x in enumerate(a) if x == "--set")
            assert a[-2:] == ["--set", "batch_size=160"]
            train.setdefault(a[a.index("--out") + 1], []).append(sets)
    assert train["RUN/vq"] == [{"residual_layers": "3", "quantizer_dropout": "0.2", "steps": "4800",
                                "decoder_steps": "9600", "batch_size": "160"}]
    assert [s["steps"] for s in train["RUN/gpt_cfg"]] == ["3000", "6000"]       # 1,500 then on to 3,000, doubled
    assert train["RUN/vq_film"][0]["steps"] == "0" and train["RUN/vq_film"][0]["decoder_steps"] == "5000"
    assert train["RUN/gpt"][0]["steps"] == str(2 * preset("gpt").steps)
    assert "RUN/vq_genr" not in train and argvs[-1][:4] == ["-m", "attt2m.cli", "weights", "pack"]


@pytest.mark.parametrize("args, message", [(["--until", "no such step"], "names no step"),
                                           (["--steps-scale", "0"], "must be > 0"),
                                           (["--set", "batch_size"], "is not KEY=VALUE")])
def test_recipe_run_options_refuse_bad_values(args, message):
    with pytest.raises(ValueError, match=message):
        R.main(["run", str(SHIPPED), "--dry-run", *args])
