"""`attt2m generate --then` on public/models samples what web/test/fixtures/timeline.json holds (which
web/test/timeline-run.test.ts and e2e/timeline.spec.ts check the browser against, bit for bit)."""
import json
import pathlib

import pytest

from attt2m.runtime import generate

FIXTURE = pathlib.Path(__file__).resolve().parents[2] / "web/test/fixtures/timeline.json"


def test_generate_then_samples_the_web_timeline_fixture(tmp_path):
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS

    if not (DEFAULT_MODELS / "manifest.json").is_file():
        pytest.skip(f"no exported model in {DEFAULT_MODELS}")
    fx = json.loads(FIXTURE.read_text())
    manifest = json.loads((DEFAULT_MODELS / "manifest.json").read_text())
    prefill = manifest["files"].get("generator_prefill", {}).get("sha256")
    if (manifest["files"]["generator_step"]["sha256"], prefill) != (fx["model"]["generator_step_sha256"],
                                                                    fx["model"].get("generator_prefill_sha256")):
        pytest.fail(f"web/test/fixtures/timeline.json is of {fx['model']['model_version']}, public/models holds "
                    f"{manifest['model_version']}: rerun .venv/bin/python web/test/make_timeline_fixture.py")
    c = fx["model"]["cases"][0]
    argv = [c["segments"][0]["text"]]
    for s in c["segments"][1:]:
        argv += ["--then", s["text"]] + ([] if s["seconds"] is None else ["--seconds", str(s["seconds"])])
    out = tmp_path / "m.json"
    assert generate.main([*argv, "--seed", str(c["seed"]), "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert [s["tokens"] for s in r["segments"]] == [s["codes"] for s in c["segments"]]
    assert [(s["start_frame"], s["end_frame"]) for s in r["segments"]] == [(s["start_frame"], s["end_frame"]) for s in c["segments"]]
    assert r["tokens"] == c["tokens"] and r["frames"] == c["frames"]
