"""`attt2m recipe run FILE`: a chain of runs written as data (a TOML file, e.g. recipes/shipped.toml).

    attt2m recipe run recipes/shipped.toml [--data data/corpus] [--out runs/shipped] [--threads 1]
                                           [--models public/models] [--dry-run]

A recipe is a list of `[[step]]` tables, each one `attt2m` command, run in order as its own process:
- a train step: `train = "vq" | "gpt" | "residual"`, `out` (the run folder, under --out), optional `vq` and `init`
  (run folders under --out), `preset` (cpu by default) and `set` (a table of config fields: `--set key=value` each); the
  command gets `--data` and `--threads` too. Train steps resume from their checkpoint, so the whole
  recipe can be run again after a crash and goes on where it stopped;
- `round_fp16 = [run folders]`: `python -m attt2m.export.round_fp16` on them;
- `command = [argv...]`: any other `attt2m` subcommand (corpus, text-cache, evaluate, export);
- `unless = PATH`: the step is skipped when PATH exists.
`--set KEY=VALUE` is given to every train step after its own (e.g. a larger `batch_size` on a GPU),
`--steps-scale F` multiplies every train step's `steps` and `decoder_steps` (its own or its preset's:
a chain F times as long, the stages in the same proportions) and `--until NAME` stops after that step.
Strings may hold {data}, {run}, {threads}, {models}, {temperature} (the app's default sampling
temperature), {training_data} (the corpus's description, from {data}/corpus.json) and {weights}
(where the chain keeps its weights in the repository: `weights/NAME` beside the recipe's folder, or
--weights; `attt2m weights pack | restore`, so a chain longer than one session goes on elsewhere)."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tomllib
from pathlib import Path

STEP_KINDS = ("train", "round_fp16", "command")
TRAIN_KEYS = {"name", "train", "out", "vq", "init", "preset", "set", "unless"}


def load_recipe(path) -> dict:
    p = Path(path)
    try:
        recipe = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"recipe {p} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"recipe {p}: not valid TOML ({e})") from None
    steps = recipe.get("step")
    if not isinstance(steps, list) or not steps:
        raise ValueError(f"recipe {p}: no [[step]] tables")
    for i, s in enumerate(steps, 1):
        kinds = [k for k in STEP_KINDS if k in s]
        if len(kinds) != 1:
            raise ValueError(f"recipe {p}, step {i} ({s.get('name', '?')}): needs exactly one of {list(STEP_KINDS)}, "
                             f"has {kinds or 'none'}")
        if "train" in s:
            extra = set(s) - TRAIN_KEYS
            if s["train"] not in ("vq", "gpt", "residual") or "out" not in s or extra:
                raise ValueError(f"recipe {p}, step {i} ({s.get('name', '?')}): a train step needs train = vq | gpt | residual "
                                 f"and out, and takes only {sorted(TRAIN_KEYS)}" + (f" (not {sorted(extra)})" if extra else ""))
    return recipe


def training_data(data: Path) -> str:
    """The manifest's `training_data` for the built-in corpus at DATA."""
    c = json.loads((data / "corpus.json").read_text())
    flags = (f" --variety {c['variety']:g}" if c.get("variety") else "") + (" --crossed" if c.get("crossed") else "")
    return ("built-in corpus (attt2m corpus build --seed %d%s): %d motions (%d train), procedural body-part actions"
            " and locomotion plus DeepMimic motion capture from the pybullet wheel retargeted to the t2m skeleton;"
            " 3-4 grammar captions per motion" % (c["seed"], flags, c["motions"], c["splits"]["train"]))


class Values(dict):
    """The {names} a recipe's strings may use; {training_data} is read only when a step uses it."""

    def __missing__(self, key):
        if key == "training_data":
            data = Path(self["data"])
            if self.get("dry_run") and not (data / "corpus.json").exists():
                return f"<the description of {data}/corpus.json>"
            return training_data(data)
        raise ValueError(f"recipe: unknown name {{{key}}} (known: data, run, threads, models, temperature, "
                         "training_data, weights)")


def fill(text, values: Values) -> str:
    return str(text).format_map(values)


def set_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


STEP_FIELDS = {"vq": ("steps", "decoder_steps"), "gpt": ("steps",), "residual": ("steps",)}


def scaled_steps(step: dict, scale: float) -> dict[str, int]:
    """A train step's `steps` (and a VQ step's `decoder_steps`) times `scale`: its own `set` values,
    else its preset's."""
    from attt2m.models.config import preset

    cfg = preset(step["train"], step.get("preset", "cpu"))
    own = step.get("set", {})
    return {k: int(round(int(own.get(k, getattr(cfg, k))) * scale)) for k in STEP_FIELDS[step["train"]]}


def step_argv(step: dict, values: Values, sets: tuple[str, ...] = (), steps_scale: float = 1.0) -> list[str]:
    """One step -> the argv after the Python interpreter; `sets` and `steps_scale` as `recipe run`'s
    --set and --steps-scale (train steps only)."""
    run = Path(values["run"])
    if "train" in step:
        argv = ["-m", "attt2m.cli", "train", step["train"], "--data", values["data"], "--out", str(run / step["out"])]
        if "vq" in step:
            argv += ["--vq", str(run / step["vq"])]
        if "init" in step:
            argv += ["--init", str(run / step["init"])]
        if "preset" in step:
            argv += ["--preset", step["preset"]]
        argv += ["--threads", values["threads"]]
        own = dict(step.get("set", {}))
        if steps_scale != 1.0:
            own.update(scaled_steps(step, steps_scale))
        for k, v in own.items():
            argv += ["--set", f"{k}={fill(set_value(v), values)}"]
        for kv in sets:
            argv += ["--set", kv]
        return argv
    if "round_fp16" in step:
        return ["-m", "attt2m.export.round_fp16", *(str(run / r) for r in step["round_fp16"])]
    return ["-m", "attt2m.cli", *(fill(a, values) for a in step["command"])]


def plan_step(i: int, step: dict, values: Values, sets: tuple[str, ...] = (),
              steps_scale: float = 1.0) -> tuple[str, str | None, list[str]]:
    """Step i (from 1) -> (name, unless path or None, argv)."""
    unless = fill(step["unless"], values) if "unless" in step else None
    return step.get("name", f"step {i}"), unless, step_argv(step, values, sets, steps_scale)


def plan(recipe: dict, values: Values) -> list[tuple[str, str | None, list[str]]]:
    """-> (name, unless path or None, argv) per step."""
    return [plan_step(i, s, values) for i, s in enumerate(recipe["step"], 1)]


def until_index(recipe: dict, name: str | None) -> int:
    """The number of steps to run for `--until NAME` (all of them for None)."""
    names = [s.get("name", f"step {i}") for i, s in enumerate(recipe["step"], 1)]
    if name is None:
        return len(names)
    if name not in names:
        raise ValueError(f"recipe: --until {name!r} names no step (the steps: {', '.join(map(repr, names))})")
    return names.index(name) + 1


def main(argv: list[str] | None = None) -> int:
    from attt2m.models.sample import DEFAULT_SAMPLING

    ap = argparse.ArgumentParser(prog="attt2m recipe", description="run a chain of runs written as data")
    sub = ap.add_subparsers(dest="action", required=True)
    r = sub.add_parser("run", help="run (or go on with) every step of a recipe")
    r.add_argument("recipe", help="a recipe file, e.g. recipes/shipped.toml")
    r.add_argument("--data", default="data/corpus", help="the dataset folder (default data/corpus)")
    r.add_argument("--out", default=None, help="the folder of the runs (default runs/NAME, NAME the recipe's)")
    r.add_argument("--threads", type=int, default=1, help="torch threads per step (default 1)")
    r.add_argument("--models", default="public/models", help="where an export step writes (default public/models)")
    r.add_argument("--weights", default=None, help="the chain's weights in the repository (default: weights/NAME "
                   "beside the recipe's folder)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config field for every train step, after the step's own (e.g. batch_size=160)")
    r.add_argument("--steps-scale", type=float, default=1.0, metavar="F",
                   help="every train step's steps and decoder_steps times F (default 1)")
    r.add_argument("--until", default=None, metavar="NAME", help="stop after the step of this name")
    r.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    a = ap.parse_args(argv)
    if a.steps_scale <= 0:
        raise ValueError(f"recipe: --steps-scale {a.steps_scale:g} must be > 0")
    for kv in a.set:
        if "=" not in kv:
            raise ValueError(f"recipe: --set {kv!r} is not KEY=VALUE")
    recipe = load_recipe(a.recipe)
    last = until_index(recipe, a.until)
    name = recipe.get("name", Path(a.recipe).stem)
    values = Values(data=a.data, run=a.out or f"runs/{name}",
                    weights=a.weights or str(Path(a.recipe).resolve().parent.parent / "weights" / name),
                    threads=str(a.threads), models=a.models, temperature=str(DEFAULT_SAMPLING["temperature"]),
                    dry_run=a.dry_run)
    for i, s in enumerate(recipe["step"][:last], 1):
        # one at a time: {training_data} needs the corpus built
        name, unless, cmd = plan_step(i, s, values, tuple(a.set), a.steps_scale)
        if unless and Path(unless).exists():
            print(f"[recipe] {i}/{last} {name}: skipped ({unless} exists)", file=sys.stderr)
            continue
        print(f"[recipe] {i}/{last} {name}: python {' '.join(cmd)}", file=sys.stderr, flush=True)
        if a.dry_run:
            print(json.dumps(cmd))
            continue
        rc = subprocess.run([sys.executable, *cmd]).returncode
        if rc:
            print(f"[recipe] step {i} ({name}) failed with exit code {rc}; run the recipe again to go on", file=sys.stderr)
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
