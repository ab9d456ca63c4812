#!/usr/bin/env bash
# web/test/fixtures/guided: a random-init tiny model (with a caption-reading decoder) exported with
# classifier-free guidance 1.5, for pipeline.test.ts (the web's two-row path against Python's
# golden.json). The text encoder and tokenizer files are not copied: the test reads public/models'
# ones and checks their sha256 against this manifest. Rerun when the export or the contract changes.
set -euo pipefail
cd "$(dirname "$0")/../.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export HF_HUB_OFFLINE=1
.venv/bin/python -m attt2m.export.random_init --preset tiny --out "$tmp" --cond-drop 0.1 --decoder-text-dim 384 >/dev/null
.venv/bin/python -m attt2m.export --gpt "$tmp/gpt" --out "$tmp/models" --guidance 1.5 >/dev/null
out=web/test/fixtures/guided
rm -rf "$out" && mkdir -p "$out"
cp "$tmp"/models/{manifest.json,golden.json,word_kv.onnx,generator_step.onnx,vq_decoder.onnx} "$out/"
# the fixture reads public/models' text encoder (the same exported graph, prepared there)
.venv/bin/python -c "import sys; sys.path.insert(0, 'web/test'); from make_residual_fixture import share_text_encoder; from pathlib import Path; share_text_encoder(Path('$out/manifest.json'))"
echo "$out: $(du -sh "$out" | cut -f1)"
