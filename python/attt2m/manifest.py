"""`manifest.json`: the one runtime contract between Python and the web app (docs/contract.md).

This module builds manifests (`attt2m export`) and validates them (the onnxruntime backend,
`from_onnx`): against the JSON Schema beside it, `manifest.schema.json` (the web's TypeScript type is
tested against the same file), then the checks a schema cannot state (lengths that follow from
`n_joints` / `feature_dim`, parents, `end_id`), and, for a model folder, every file's size and sha256.

No torch and no numpy here: the runtime path imports this module (tested).
"""
from __future__ import annotations

import datetime as dt
import hashlib
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

SCHEMA_FILE = "manifest.schema.json"
SCHEMA: dict = json.loads(resources.files("attt2m").joinpath(SCHEMA_FILE).read_text(encoding="utf-8"))
FORMAT: str = SCHEMA["properties"]["format"]["const"]
VERSION: int = SCHEMA["properties"]["version"]["const"]   # raised with every breaking change (docs/contract.md)
_FILES: dict = SCHEMA["properties"]["files"]
# The ONNX graphs a model folder may hold: the schema's `files` entries of the graph kind (which of
# them every model has is the schema's `required`)
GRAPH_KEYS: tuple[str, ...] = tuple(k for k, v in _FILES["properties"].items() if v == {"$ref": "#/$defs/graph"})


class ManifestError(ValueError):
    """A manifest or a file it names is missing, malformed or not the one exported."""


# --- building (attt2m export) --------------------------------------------------------------------

def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def file_entry(out: Path, name: str) -> dict:
    p = out / name
    if not p.is_file():
        raise FileNotFoundError(f"manifest: {p} was not written")
    return {"path": name, "bytes": p.stat().st_size, "sha256": sha256(p)}


def build_manifest(*, out: Path, files: dict[str, str], skel, mean, std,
                   text: dict, generator: dict, decoder: dict, sampling: dict, model_version: str,
                   training_data: str, evaluation: dict | None, precision: dict, residual: dict | None = None) -> dict:
    """`files`: manifest key -> file name in `out` (each is hashed here); `residual`: the residual
    generator's fields, None without one. The result is validated (ManifestError naming the field),
    so an export never writes a manifest the readers refuse."""
    m = {
        "format": FORMAT, "version": VERSION, "model_version": model_version,
        "created": dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat(),
        "skeleton": skel.to_dict(),
        "normalisation": {"mean": [float(v) for v in mean], "std": [float(v) for v in std],
                          "applied_in_decoder": True},
        "text": text,
        "generator": generator,
        "decoder": decoder,
        "sampling": sampling,
        "residual": residual,
        "files": {key: file_entry(out, name) for key, name in files.items()},
        "training_data": training_data,
        "evaluation": evaluation,
        "precision": precision,
    }
    return validate(m, f"the manifest for {out}")


def write_manifest(manifest: dict, out: Path) -> Path:
    p = out / "manifest.json"
    p.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return p


def read_evaluation(path: Path | None) -> dict | None:
    """The shipped model's evaluation figures, as `attt2m evaluate` wrote them; None when not given."""
    if path is None:
        return None
    try:
        ev = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"--eval {path}: no such file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"--eval {path}: not JSON ({e})") from None
    if not isinstance(ev, dict) or not ev:
        raise ValueError(f"--eval {path}: expected a non-empty JSON object, got {type(ev).__name__}")
    return ev


def hash_files(paths: list[Path]) -> str:
    """sha256 over the files' sha256 digests, in order."""
    h = hashlib.sha256()
    for p in paths:
        h.update(bytes.fromhex(sha256(p)))
    return h.hexdigest()


def check_budget(files: dict, max_bytes: int) -> int:
    """Total bytes of the manifest's files; RuntimeError naming every file when over max_bytes."""
    total = sum(e["bytes"] for _, e in entries(files))
    if total > max_bytes:
        raise RuntimeError(f"exported files total {total} bytes > --max-bytes {max_bytes}: "
                           + ", ".join(f"{e['path']} {e['bytes']}" for _, e in entries(files)))
    return total


# --- validating (the readers) --------------------------------------------------------------------

@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    return jsonschema.Draft202012Validator(SCHEMA)


def _field(path, key=None) -> str:
    parts = [str(p) for p in path] + ([str(key)] if key is not None else [])
    return ".".join(parts) if parts else "(top level)"


def _short(value) -> str:
    s = json.dumps(value)
    return s if len(s) <= 60 else s[:57] + "..."


_LIMITS = {"minimum": "must be >= {}", "maximum": "must be <= {}", "exclusiveMinimum": "must be > {}",
           "minLength": "must have at least {} characters", "minItems": "must have at least {} entries",
           "minProperties": "must have at least {} fields", "pattern": "must match {}"}


def _schema_error(e, m: dict) -> str:
    """One jsonschema error as `field a.b.c ...`."""
    field = _field(e.absolute_path)
    if e.validator == "required":
        missing = [k for k in e.validator_value if k not in e.instance]
        return f"field {_field(e.absolute_path, missing[0])} missing"
    if e.validator == "additionalProperties":
        extra = sorted(set(e.instance) - set(e.schema.get("properties", {})))
        return f"field {_field(e.absolute_path, extra[0])} is not part of manifest version {VERSION}"
    if e.validator == "type":
        want = e.validator_value if isinstance(e.validator_value, str) else " or ".join(e.validator_value)
        return f"field {field} must be of type {want}, got {_short(e.instance)}"
    if e.validator == "const":
        why = ""
        if {"then", "else"} & set(e.schema_path):   # decoder.inputs follows decoder.reads_sentence,
            part, flag = {"decoder": ("decoder", "reads_sentence"),      # residual.inputs residual.word_attention
                          "residual": ("residual", "word_attention")}[str(e.absolute_path[0])]
            why = f" as {part}.{flag} is {json.dumps(m[part][flag])}"
        return f"field {field} is {_short(e.instance)}, must be {json.dumps(e.validator_value)}{why}"
    if e.validator == "enum":
        return f"field {field} is {_short(e.instance)}, must be one of {', '.join(map(_short, e.validator_value))}"
    if e.validator in ("minLength", "minItems", "minProperties") and e.validator_value == 1:
        return f"field {field} = {_short(e.instance)} must not be empty"
    if e.validator in _LIMITS:
        return f"field {field} = {_short(e.instance)} {_LIMITS[e.validator].format(e.validator_value)}"
    return f"field {field}: {e.message}"


def block_bytes(kind: str, shape: list[int]) -> int:
    """Bytes of a prepared graph's weights block (attt2m.export.prepare): 4-byte aligned parts."""
    n = 1
    for d in shape:
        n *= d
    return n + -n % 4 + 4 * shape[0] * shape[2] if kind == "i8" else 2 * n + -(2 * n) % 4


def _semantic_errors(m: dict):
    """What the schema cannot state; `m` is schema-valid."""
    sk = m["skeleton"]
    J, D = sk["n_joints"], sk["feature_dim"]
    if D < 4 + 3 * (J - 1):
        yield f"field skeleton.feature_dim = {D} is too small for {J} joints (at least {4 + 3 * (J - 1)})"
    for key in ("joint_names", "parents"):
        if len(sk[key]) != J:
            yield f"field skeleton.{key} has {len(sk[key])} entries, n_joints is {J}"
    for j, p in enumerate(sk["parents"]):
        if (p != -1) if j == 0 else not 0 <= p < j:
            yield f"field skeleton.parents.{j} = {p} is not a valid parent"
    joints = {f"kinematic_chain.{i}": c for i, c in enumerate(sk["kinematic_chain"])}
    joints |= {"feet_left": sk["feet_left"], "feet_right": sk["feet_right"],
               "grounding.foot_joints": sk["grounding"]["foot_joints"]}
    for key, js in joints.items():
        if any(j >= J for j in js):
            yield f"field skeleton.{key} = {js} names a joint >= n_joints {J}"
    g = sk["grounding"]
    if len(g["foot_joints"]) != len(g["contact_dims"]):
        yield (f"field skeleton.grounding.foot_joints has {len(g['foot_joints'])} entries, "
               f"contact_dims {len(g['contact_dims'])}")
    if any(d >= D for d in g["contact_dims"]):
        yield f"field skeleton.grounding.contact_dims = {g['contact_dims']} names a dim >= feature_dim {D}"
    rig = sk["rig"]
    if rig is not None:
        if len(rig["rest_offsets"]) != J:
            yield f"field skeleton.rig.rest_offsets has {len(rig['rest_offsets'])} entries, n_joints is {J}"
        if len(rig["smoothing"]) % 2 != 1:
            yield f"field skeleton.rig.smoothing has {len(rig['smoothing'])} weights, an odd number is needed"
        used = [j for f in rig["frames"] for j in f] + [j for leg in rig["legs"] for j in leg]
        if any(j >= J for j in used):
            yield f"field skeleton.rig names a joint >= n_joints {J}"
        elif any(j not in g["foot_joints"] for leg in rig["legs"] for j in leg[2:]):
            yield "field skeleton.rig.legs: each leg's ankle and toe must be in grounding.foot_joints"
    for key in ("mean", "std"):
        if len(m["normalisation"][key]) != D:
            yield f"field normalisation.{key} has {len(m['normalisation'][key])} entries, feature_dim is {D}"
    gen = m["generator"]
    K = gen["codebook_size"]
    if gen["end_id"] != K:
        yield f"field generator.end_id = {gen['end_id']} must equal codebook_size {K}"
    if gen["pad_id"] != K + 1:
        yield f"field generator.pad_id = {gen['pad_id']} must equal codebook_size + 1 = {K + 1}"
    for key in ("tokenizer", "tokenizer_config"):
        if m["text"]["files"][key] != m["files"][key]["path"]:
            yield f"field text.files.{key} = {m['text']['files'][key]!r} is not files.{key}.path {m['files'][key]['path']!r}"
    if ("generator_prefill" in m["files"]) != ("generator_prefill" in m["precision"]):
        yield "fields files.generator_prefill and precision.generator_prefill: both or neither"
    for key, e in m["files"].items():
        if "weights" in e:
            w = e["weights"]
            need = sum(block_bytes(b["kind"], b["shape"]) for b in w["blocks"])
            if need != w["bytes"]:
                yield f"field files.{key}.weights.blocks need {need} bytes, files.{key}.weights.bytes is {w['bytes']}"
    res, L = m["residual"], m["decoder"]["code_layers"]
    if res is None:
        if L != 1:
            yield f"field decoder.code_layers = {L} must be 1 without a residual generator (residual is null)"
        for part in ("files", "precision"):
            if "residual_step" in m[part]:
                yield f"field {part}.residual_step is there, but residual is null (no residual generator)"
    else:
        if L != res["layers"] + 1:
            yield f"field decoder.code_layers = {L} must equal residual.layers + 1 = {res['layers'] + 1}"
        for part in ("files", "precision"):
            if "residual_step" not in m[part]:
                yield f"field {part}.residual_step missing (residual is not null)"
        if res["sampling"]["guidance"] != 1 and not res["cond_drop"] > 0:
            yield (f"field residual.sampling.guidance = {res['sampling']['guidance']} needs residual.cond_drop > 0 "
                   "(a residual generator trained without empty captions)")


def validate(m, where: str = "manifest.json") -> dict:
    """`m` (a parsed manifest.json) as it is when it is a valid manifest of this VERSION, else
    ManifestError `where: ...` naming the version or the first bad field."""
    if not isinstance(m, dict):
        raise ManifestError(f"{where}: expected a JSON object, got {type(m).__name__}")
    if m.get("format") != FORMAT:
        raise ManifestError(f"{where}: format {m.get('format')!r} is not {FORMAT!r}: not an attt2m manifest")
    v = m.get("version")
    if v != VERSION:
        how = ("written by a newer attt2m: update this one" if isinstance(v, (int, float)) and v > VERSION
               else "an older export: re-export it with this attt2m (attt2m export ...)")
        raise ManifestError(f"{where}: manifest version {v!r}, this attt2m reads version {VERSION} only ({how}; "
                            "docs/contract.md \"Versions\")")
    errors = sorted(_validator().iter_errors(m), key=lambda e: (list(map(str, e.absolute_path)), str(e.validator)))
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ManifestError(f"{where}: {_schema_error(errors[0], m)}{more}")
    for problem in _semantic_errors(m):
        raise ManifestError(f"{where}: {problem}")
    return m


def _parse(path: Path, missing: str):
    """`path` parsed as JSON, not validated; ManifestError when it is missing or not JSON."""
    if not path.is_file():
        raise ManifestError(f"{path}: {missing}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ManifestError(f"{path}: not JSON ({e})") from None


def read_manifest(model_dir: str | Path) -> dict:
    """`model_dir`/manifest.json, parsed and validated (ManifestError otherwise)."""
    path = Path(model_dir) / "manifest.json"
    return validate(_parse(path, "no manifest (export one: attt2m export ...)"), str(path))


def entries(files: dict) -> list[tuple[str, dict]]:
    """(key, entry) of every file a manifest's `files` names, a prepared graph's weights file too."""
    return [x for key, e in files.items()
            for x in [(key, e)] + ([(f"{key}.weights", e["weights"])] if "weights" in e else [])]


def verify_files(manifest: dict, model_dir: str | Path) -> None:
    """Every file of the manifest exists with its recorded size and sha256, else ManifestError."""
    for key, entry in entries(manifest["files"]):
        p = Path(model_dir) / entry["path"]
        if not p.is_file():
            raise ManifestError(f"{p}: missing (manifest files.{key})")
        if p.stat().st_size != entry["bytes"]:
            raise ManifestError(f"{p}: {p.stat().st_size} bytes, manifest files.{key} says {entry['bytes']}")
        got = sha256(p)
        if got != entry["sha256"]:
            raise ManifestError(f"{p}: sha256 {got} does not match manifest files.{key} {entry['sha256']} "
                                "(the file changed after export: re-export or restore it)")


# --- upgrading (a manifest of the version before, whose graphs this version reads as they are) ----

UPGRADABLE = (7, 8, 9)  # the versions `upgrade` takes: 8 added fields a model without them has, 9 and 10 optional ones


def upgrade(m: dict, where: str = "manifest.json") -> dict:
    """A version-7, -8 or -9 manifest as this VERSION (10), its graphs and every other field as they are:
    from 7, `residual` null (no residual generator) and `decoder.code_layers` 1 (vq_decoder.onnx reads
    codes [1, M]); from 8 and 9 nothing but the version (version 9 only added the optional
    `generator_prefill`: without it a timeline's prefix is stepped; 10 a graph's optional `weights`:
    without them a graph is opened as exported). A manifest of this VERSION is
    returned as it is; any other version is a ManifestError. The result is validated, and its keys
    are in build_manifest's order."""
    if not isinstance(m, dict):
        raise ManifestError(f"{where}: expected a JSON object, got {type(m).__name__}")
    v = m.get("version")
    if v == VERSION:
        return validate(m, where)
    if m.get("format") != FORMAT or v not in UPGRADABLE:
        raise ManifestError(f"{where}: manifest version {v!r}: --upgrade turns version 7, 8 or 9 into {VERSION} only "
                            "(re-export an older one with attt2m export)")
    if v == 7 and ("residual" in m or "code_layers" in m.get("decoder", {})):
        raise ManifestError(f"{where}: a version-7 manifest with version-8 fields: not upgraded")
    if v < 9 and ("generator_prefill" in m.get("files", {}) or "generator_prefill" in m.get("precision", {})):
        raise ManifestError(f"{where}: a version-{v} manifest with version-9 fields: not upgraded")
    if any(isinstance(e, dict) and "weights" in e for e in m.get("files", {}).values()):
        raise ManifestError(f"{where}: a version-{v} manifest with version-10 fields: not upgraded")
    order = ["format", "version", "model_version", "created", "skeleton", "normalisation", "text", "generator",
             "decoder", "sampling", "residual", "files", "training_data", "evaluation", "precision"]
    new = {**m, "version": VERSION}
    if v == 7:
        new = {**new, "decoder": {**m["decoder"], "code_layers": 1}, "residual": None}
    new = {**{k: new[k] for k in order if k in new}, **{k: v for k, v in new.items() if k not in order}}
    return validate(new, where)


def upgrade_dir(model_dir: str | Path) -> bool:
    """`model_dir`/manifest.json upgraded in place (`upgrade`); no file it names changes (their sizes and
    sha256 are checked when they are there: a fixture folder may lack the shared text encoder).
    -> the version it was when it was rewritten, None when it already was this version."""
    path = Path(model_dir) / "manifest.json"
    m = _parse(path, "no manifest")
    new = upgrade(m, str(path))
    if new is m:
        return None
    verify_files({**new, "files": {k: e for k, e in new["files"].items() if (Path(model_dir) / e["path"]).is_file()}},
                 model_dir)
    write_manifest(new, Path(model_dir))
    return int(m["version"])


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m attt2m.manifest",
                                 description="check or upgrade exported manifests (docs/contract.md \"Versions\")")
    ap.add_argument("--upgrade", nargs="+", metavar="DIR", required=True,
                    help=f"rewrite DIR/manifest.json of version 7, 8 or 9 as version {VERSION} (no graph changes)")
    a = ap.parse_args(argv)
    for d in a.upgrade:
        try:
            done = upgrade_dir(d)
        except ManifestError as e:
            print(f"attt2m.manifest: {e}", file=sys.stderr)
            return 2
        print(f"{d}/manifest.json: " + (f"version {done} -> {VERSION}" if done else f"already version {VERSION}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
