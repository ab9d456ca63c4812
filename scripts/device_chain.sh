#!/usr/bin/env bash
# The shipped chain (recipes/shipped.toml) trained from nothing on a GPU machine (docs/device.md):
# the corpus built there, its text features from the carried MiniLM, every training stage F times as
# long with larger batches, then the weights a CPU session needs back in $OUT. Run with the device
# tool from the repository root, carry [".device"] (scripts/device_prepare.py makes it):
#
#   bash scripts/device_chain.sh          # env: DEVICE_SCALE (2), DEVICE_SETS ("batch_size=160"),
#                                         # DEVICE_WAIT_S (540), DEVICE_CORPUS ("--seed 0 --variety 1 --crossed"),
#                                         # DEVICE_THREADS (8), DEVICE_ROOT (/tmp/attt2m), OUT ($DEVICE_ROOT/out)
#
# Stopped DEVICE_WAIT_S after it started, it keeps what it has: run it again on the same machine (within its warm
# time) and every stage goes on from its checkpoint; the finished stages' weights are in $OUT either
# way. On this machine, tiny: DEVICE_SCALE=0.002 DEVICE_SETS="batch_size=8" DEVICE_CORPUS="--seed 0
# --limit 60" bash scripts/device_chain.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT_DIR=${DEVICE_ROOT:-/tmp/attt2m}
OUT=${OUT:-$ROOT_DIR/out}
SCALE=${DEVICE_SCALE:-2}
SETS=${DEVICE_SETS:-batch_size=160}
WAIT=${DEVICE_WAIT_S:-540}
CORPUS=${DEVICE_CORPUS:---seed 0 --variety 1 --crossed}
THREADS=${DEVICE_THREADS:-8}
PY=${PYTHON:-python3}
mkdir -p "$ROOT_DIR" "$OUT"
[ -d .device/minilm ] && [ -d .device/mocap ] || { echo "device_chain: .device/ is missing: run scripts/device_prepare.py here and carry .device" >&2; exit 2; }
export PYTHONPATH="$PWD/python${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
export ATTT2M_MOCAP_DIR="$PWD/.device/mocap" ATTT2M_MINILM_DIR="$ROOT_DIR/minilm"
if [ ! -f "$ATTT2M_MINILM_DIR/model.safetensors" ]; then
  mkdir -p "$ATTT2M_MINILM_DIR"
  cp .device/minilm/*.json .device/minilm/vocab.txt "$ATTT2M_MINILM_DIR/"
  gzip -dc .device/minilm/model.safetensors.gz > "$ATTT2M_MINILM_DIR/model.safetensors"
fi
log="$OUT/chain.log"
{
  echo "== $(date -u +%FT%TZ) device_chain: scale $SCALE, sets $SETS, corpus $CORPUS, wait ${WAIT}s"
  $PY - <<'EOF'
import torch
print("torch", torch.__version__, "cuda", torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else "")
EOF
} | tee -a "$log"
data="$ROOT_DIR/corpus"
if [ ! -f "$data/corpus.json" ]; then
  # shellcheck disable=SC2086
  $PY -m attt2m.cli corpus build --out "$data" $CORPUS 2>&1 | tail -3 | tee -a "$log"
fi
args=(recipe run recipes/shipped.toml --data "$data" --out "$ROOT_DIR/runs" --weights "$ROOT_DIR/weights"
      --threads "$THREADS" --steps-scale "$SCALE" --until "vq_genr3h into the repository")
for kv in $SETS; do args+=(--set "$kv"); done
start=$SECONDS
left=$((WAIT - SECONDS))          # DEVICE_WAIT_S counts from the script's start: the corpus is in it
[ "$left" -gt 30 ] || { echo "device_chain: no time left for the recipe (DEVICE_WAIT_S $WAIT)" | tee -a "$log"; exit 124; }
set +e
timeout "$left" $PY -m attt2m.cli "${args[@]}" 2>&1 | grep --line-buffered -E '^\[recipe\]|Error|error|Traceback' | while IFS= read -r line; do
  echo "$((SECONDS - start))s $line"
done | tee -a "$log"
rc=${PIPESTATUS[0]}
set -e
echo "== $(date -u +%FT%TZ) recipe exit $rc after $((SECONDS - start)) s (124: stopped at DEVICE_WAIT_S; run again to go on)" | tee -a "$log"
# What a CPU session needs to export, evaluate and go on (5 files, about 42 MB: the limits on what
# comes back are 8 files, 16 MiB each, 64 MiB in all): the VQ-VAE (encoder and codebooks), the
# guided generator (the distillation's teacher), the distilled and residual generators, the last decoder
for w in vq gpt_cfg gpt_distill residual vq_genr3h; do
  [ -f "$ROOT_DIR/weights/$w.pt" ] && cp "$ROOT_DIR/weights/$w.pt" "$OUT/"
done
for run in "$ROOT_DIR"/runs/*/; do
  [ -f "$run/metrics.jsonl" ] && tail -n 3 "$run/metrics.jsonl" | sed "s|^|$(basename "$run"): |" >> "$OUT/metrics_tail.txt"
done
ls -la "$OUT" | tee -a "$log"
exit "$rc"
