#!/usr/bin/env bash
# Rebuilds the shipped default model (public/models/) from nothing, on this 2-core CPU:
# corpus (~4 min), text cache (~1 min), VQ-VAE (2,400 steps + 4,800 + 4,800 + 4,800 of the decoder alone), GLA generator
# (3,000 steps + 1,500, then 1,500 with cond_drop for guidance, then 2,000 distilling the guided one into a
# shallower generator that samples in one row), the caption-reading decoder (2,500 steps of the decoder alone, from the VQ-VAE,
# then 3 x 2,500 more on the generator's codes),
# evaluator, evaluation, export. The README records the wall times of the run that made the
# committed files. Every stage resumes where it stopped when run again (checkpoints).
# Run it in the background:  nohup bash scripts/train_shipped.sh > runs/shipped.log 2>&1 &
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cd "$ROOT"
ensure_venv
export HF_HUB_OFFLINE=1
A=.venv/bin/attt2m
DATA=${DATA:-data/corpus}
RUN=${RUN:-runs/shipped}
T=${THREADS:-1}            # 1 torch thread per process: faster than 2 on a shared 2-core machine
[ -f "$DATA/corpus.json" ] || $A corpus build --out "$DATA" --seed 0
[ -f "$DATA/cache/text_minilm.npz" ] || $A text-cache "$DATA"
$A train vq  --data "$DATA" --out "$RUN/vq" --threads "$T"
# the shipped decoder: the finished run extended twice by 4,800 more decoder-only steps (each time
# its lr schedule starts again at full rate; the codes do not change). When the script runs again,
# each line finds the run's own last config and goes on from its last checkpoint (a line whose
# total is already reached trains nothing).
$A train vq  --data "$DATA" --out "$RUN/vq" --threads "$T" --set decoder_steps=9600
$A train vq  --data "$DATA" --out "$RUN/vq" --threads "$T" --set decoder_steps=14400
$A train gpt --data "$DATA" --vq "$RUN/vq" --out "$RUN/gpt" --threads "$T"
# the shipped generator: the finished 3,000-step run extended to 4,500 steps the same way
$A train gpt --data "$DATA" --vq "$RUN/vq" --out "$RUN/gpt" --threads "$T" --set steps=4500
# generator + decoder weights stored as fp16 (compute fp32) to stay under the 40 MB budget; the
# checkpoints are rounded the same way first, so the evaluation, `attt2m generate --checkpoint RUN` and the shipped files are one model
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/vq" "$RUN/gpt"
# the shipped generator samples with classifier-free guidance (not in the paper; docs/models.md
# "Classifier-free guidance"): a new run from the finished generator, 1,500 steps in which 10 % of
# the captions are replaced by the empty caption (zero features), other batches (seed 1)
$A train gpt --data "$DATA" --vq "$RUN/vq" --out "$RUN/gpt_cfg" --init "$RUN/gpt" --threads "$T" \
   --set steps=1500 --set cond_drop=0.1 --set seed=1
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/gpt_cfg"
# the shipped generator (docs/models.md "Guidance distilled into a shallower generator"): 2 of the 4
# Trans_global blocks (the first and the last of the guided generator's), 2,000 steps learning the guided
# generator's next-code distribution at guidance 1.5 (KL divergence): guided sampling in one batch row
$A train gpt --data "$DATA" --vq "$RUN/vq" --out "$RUN/gpt_distill" --init "$RUN/gpt_cfg" --threads "$T" \
   --set steps=2000 --set cond_drop=0 --set teacher="$RUN/gpt_cfg" --set teacher_guidance=1.5 \
   --set n_layer_global=2 --set init_global_layers=0,3 --set seed=2
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/gpt_distill"
# the shipped decoder reads the caption too (not in the paper; docs/models.md "Where the pace is
# lost"): a new run from the finished VQ-VAE, 2,500 steps of the decoder alone (same codes) with
# FiLM layers from the sentence feature and the window-peak speed loss; the generator is unchanged
$A train vq  --data "$DATA" --out "$RUN/vq_film" --init "$RUN/vq" --threads "$T" \
   --set steps=0 --set decoder_steps=2500 --set decoder_text_dim=384 --set alpha_end_peak=1
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/vq_film"
# the shipped decoder also learns from the generator's codes (not in the paper; docs/models.md "The
# decoder learns from the generator's codes"): three more decoder-only runs of 2,500 steps in which the
# shipped generator, given each clip's true earlier codes and the window's caption, samples the codes
# of half (then all, twice) of the windows; the codes the generator is trained on do not change
$A train vq  --data "$DATA" --out "$RUN/vq_gen0" --init "$RUN/vq_film" --threads "$T" \
   --set steps=0 --set decoder_steps=2500 --set decoder_text_dim=384 --set alpha_end_peak=1 \
   --set generator="$RUN/gpt_distill" --set generator_share=0.5
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/vq_gen0"
$A train vq  --data "$DATA" --out "$RUN/vq_gen1" --init "$RUN/vq_gen0" --threads "$T" \
   --set steps=0 --set decoder_steps=2500 --set decoder_text_dim=384 --set alpha_end_peak=1 \
   --set generator="$RUN/gpt_distill" --set generator_share=1
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/vq_gen1"
$A train vq  --data "$DATA" --out "$RUN/vq_gen" --init "$RUN/vq_gen1" --threads "$T" \
   --set steps=0 --set decoder_steps=2500 --set decoder_text_dim=384 --set alpha_end_peak=1 \
   --set generator="$RUN/gpt_distill" --set generator_share=1
.venv/bin/python -m attt2m.export.round_fp16 "$RUN/vq_gen"
[ -f "$RUN/evaluator/evaluator.pt" ] || $A evaluate train-evaluator --data "$DATA" --out "$RUN/evaluator" --threads "$T"
# reduced protocol (5 repetitions, 20 MultiModality texts x 10): the full one is ~70 min per row here;
# at the app's sampling temperature (attt2m.models.sample.DEFAULT_SAMPLING, chosen on val: docs/models.md)
TEMP=$(.venv/bin/python -c 'from attt2m.models.sample import DEFAULT_SAMPLING; print(DEFAULT_SAMPLING["temperature"])')
# no --guidance: the distilled generator has the guidance in its weights and samples one row (guidance 1;
# its export's default too, as it was trained without cond_drop)
$A evaluate run --data "$DATA" --evaluator "$RUN/evaluator/evaluator.pt" --gpt "shipped=$RUN/gpt_distill" --vq "$RUN/vq_gen" \
   --out "$RUN/eval" --reps 5 --mm-texts 20 --mm-samples 10 --threads "$T" --temperature "$TEMP"
$A export --vq "$RUN/vq_gen" --gpt "$RUN/gpt_distill" --out public/models --graph-weights fp16 \
   --eval "$RUN/eval/results.json" \
   --training-data "$(python3 -c 'import json, sys
c = json.load(open(sys.argv[1]))
print("built-in corpus (attt2m corpus build --seed %d): %d motions (%d train), procedural body-part actions"
      " and locomotion plus DeepMimic motion capture from the pybullet wheel retargeted to the t2m skeleton;"
      " 3-4 grammar captions per motion" % (c["seed"], c["motions"], c["splits"]["train"]))' "$DATA/corpus.json")"
