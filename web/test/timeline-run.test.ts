// A timeline of prompts through the whole browser pipeline in Node (onnxruntime-web WASM) on the
// shipped model, against Python's (fixtures/timeline.json, make_timeline_fixture.py: attt2m
// generate --then's sample_timeline / decode_timeline through Python onnxruntime): each segment's
// tokens bit for bit, its frames, the spliced features around the boundaries and the joints.
import { describe, expect, it } from "vitest";
import { existsSync, readFileSync } from "node:fs";
import * as ort from "onnxruntime-web";
import { parseManifest } from "../src/manifest";
import { fp32Weights, openGraph } from "../src/prepared";
import { PromptTokenizer } from "../src/text";
import { MotionGenerator } from "../src/pipeline";
import { runTimeline } from "../src/timeline-run";
import type { SegmentMotion } from "../src/protocol";

const models = new URL("../../public/models/", import.meta.url);
const fx = JSON.parse(readFileSync(new URL("./fixtures/timeline.json", import.meta.url), "utf8"));

interface Case {
  seed: number;
  segments: { text: string; seconds: number | null; codes: number[]; prefix: number; start_frame: number; end_frame: number; residual_codes?: number[][] }[];
  tokens: number[];
  frames: number;
  features_sample?: { frames: number[]; values: number[][] };
  joints_sample?: { frames: number[]; values: number[][][] };
}

describe.skipIf(!existsSync(new URL("manifest.json", models)) || !!process.env.ATTT2M_PUBLIC_DIR)("a timeline of prompts on public/models (fixtures/timeline.json)", () => {
  const setup = async () => {
    const manifest = parseManifest(JSON.parse(readFileSync(new URL("manifest.json", models), "utf8")));
    expect(manifest.files.generator_step.sha256, `fixtures/timeline.json was made with ${fx.model.model_version}, public/models holds ${manifest.model_version}: rerun .venv/bin/python web/test/make_timeline_fixture.py`).toBe(fx.model.generator_step_sha256);
    expect(manifest.files.vq_decoder.sha256).toBe(fx.model.vq_decoder_sha256);
    expect(manifest.files.generator_prefill?.sha256 ?? null, "the prefill graph (or none) the fixture was made with").toBe(fx.model.generator_prefill_sha256 ?? null);
    const file = (k: "text_encoder" | "word_kv" | "generator_step" | "generator_prefill" | "vq_decoder" | "residual_step" | "tokenizer" | "tokenizer_config") => readFileSync(new URL(manifest.files[k]!.path, models));
    const tok = new PromptTokenizer(JSON.parse(file("tokenizer").toString()), JSON.parse(file("tokenizer_config").toString()), manifest.text);
    ort.env.wasm.numThreads = 1;
    const open = (k: "text_encoder" | "word_kv" | "generator_step" | "generator_prefill" | "vq_decoder" | "residual_step") => {
      const w = manifest.files[k]!.weights;
      return openGraph(ort, new Uint8Array(file(k)), w && { entry: w, fp32: fp32Weights(new Uint8Array(readFileSync(new URL(w.path, models))), w.blocks) });
    };
    const residualStep = manifest.residual ? await open("residual_step") : undefined; // a residual generator's passes
    const generatorPrefill = manifest.files.generator_prefill ? open("generator_prefill") : undefined; // a segment's prefix in one run
    return { manifest, gen: new MotionGenerator(ort, manifest, tok, { textEncoder: await open("text_encoder"), wordKv: await open("word_kv"), generatorStep: await open("generator_step"), vqDecoder: await open("vq_decoder"), residualStep, generatorPrefill }) };
  };

  it("gives Python's tokens segment by segment, its frames, features and joints", async () => {
    const { manifest, gen } = await setup();
    const J = manifest.skeleton.n_joints;
    const D = manifest.skeleton.feature_dim;
    for (const c of fx.model.cases as Case[]) {
      const seen: { index: number; frames: number }[] = [];
      let last: { features: Float32Array; joints: Float32Array; frames: number } | null = null;
      const segs = (await runTimeline(gen, c.segments.map((s) => ({ text: s.text, seconds: s.seconds })), c.seed, {
        onSegment: (s, m) => {
          seen.push({ index: s.index, frames: m.frames });
          last = m;
        },
      }))!;
      const what = `seed ${c.seed}`;
      expect(segs.map((s) => s.tokens), what).toEqual(c.segments.map((s) => s.codes));
      expect(segs.map((s) => s.prefix), what).toEqual(c.segments.map((s) => s.prefix));
      expect(segs.map((s) => [s.start, s.end]), what).toEqual(c.segments.map((s) => [s.start_frame, s.end_frame]));
      expect(seen, "one call per segment, in order, the motion growing").toEqual(c.segments.map((s, k) => ({ index: k, frames: s.end_frame })));
      const m = last!;
      expect(m.frames).toBe(c.frames);
      attentionRows(segs, manifest.generator.n_layer_local * manifest.generator.n_head);
      if (c.features_sample) {
        let worst = 0;
        c.features_sample.frames.forEach((f, i) => c.features_sample!.values[i].forEach((v, d) => (worst = Math.max(worst, Math.abs(m.features[f * D + d] - v)))));
        expect(worst, `${what}: the spliced features around the boundaries`).toBeLessThan(1e-4); // measured 1.8e-7
      }
      if (c.joints_sample) {
        c.joints_sample.frames.forEach((f, i) => {
          const want = c.joints_sample!.values[i].flat();
          const got = Array.from(m.joints.subarray(f * J * 3, (f + 1) * J * 3));
          expect(Math.max(...got.map((v, j) => Math.abs(v - want[j]))), `${what}: joints of frame ${f}`).toBeLessThan(1e-3);
        });
      }
    }
  }, 180_000);

  // golden.json's timelines (export/golden.py TIMELINES): the same checks
  const golden = JSON.parse(readFileSync(new URL("golden.json", models), "utf8"));
  it.skipIf(!golden.timelines)("reproduces golden.json's timelines: tokens bit for bit, joints within 1e-3", async () => {
    const { manifest, gen } = await setup();
    const J = manifest.skeleton.n_joints;
    for (const t of golden.timelines as { seed: number; segments: { text: string; seconds: number | null; tokens: number[]; prefix: number; start_frame: number; end_frame: number }[]; tokens: number[]; frames: number; joints_sample: { frames: number[]; values: number[][][] } }[]) {
      let joints: Float32Array = new Float32Array(0);
      const segs = (await runTimeline(gen, t.segments.map((s) => ({ text: s.text, seconds: s.seconds })), t.seed, { onSegment: (_, m) => (joints = m.joints) }))!;
      expect(segs.map((s) => s.tokens), `golden timeline, seed ${t.seed}`).toEqual(t.segments.map((s) => s.tokens));
      expect(segs.map((s) => [s.prefix, s.start, s.end])).toEqual(t.segments.map((s) => [s.prefix, s.start_frame, s.end_frame]));
      expect(joints.length).toBe(t.frames * J * 3);
      t.joints_sample.frames.forEach((f, i) => {
        const want = t.joints_sample.values[i].flat();
        const got = Array.from(joints.subarray(f * J * 3, (f + 1) * J * 3));
        expect(Math.max(...got.map((v, j) => Math.abs(v - want[j]))), `joints of frame ${f}`).toBeLessThan(1e-3);
      });
    }
  }, 120_000);

  it("a one-segment timeline is the prompt alone; a superseded timeline stops", async () => {
    const { gen } = await setup();
    const c = (fx.model.cases as Case[])[0];
    const one = (await runTimeline(gen, [{ text: c.segments[0].text, seconds: null }], c.seed, { onSegment: () => {} }))!;
    const alone = (await gen.generate(c.segments[0].text, c.seed, null))!;
    expect(one[0].tokens).toEqual(alone.tokens);
    expect(Array.from(one[0].attention)).toEqual(Array.from(alone.attention));
    let segments = 0;
    const r = await runTimeline(gen, c.segments.map((s) => ({ text: s.text, seconds: s.seconds })), c.seed, { onSegment: () => segments++, shouldStop: () => segments >= 1 });
    expect(r).toBeNull();
    expect(segments).toBe(1);
    await expect(runTimeline(gen, [{ text: "walk", seconds: null }, { text: "🙂🙂", seconds: 2 }], 1, { onSegment: () => {} })).resolves.toHaveLength(2); // [UNK] is a word piece
  }, 120_000);
});

// a residual generator and a decoder of every layer (fixtures/residual, code_layers 3): each
// segment's residual passes over its own codes with its seed, the decode reading every layer's
// rows, as Python's sample_timeline does; its text encoder is public/models'
const residual = new URL("./fixtures/residual/", import.meta.url);
describe.skipIf(!existsSync(new URL("manifest.json", residual)) || !existsSync(new URL("manifest.json", models)))("a timeline on fixtures/residual (a decoder of every layer)", () => {
  it("gives Python's codes of every layer, frames and features", async () => {
    const r = fx.residual as Case & { code_layers: number; model_version: string };
    const manifest = parseManifest(JSON.parse(readFileSync(new URL("manifest.json", residual), "utf8")));
    expect(manifest.model_version, "rerun .venv/bin/python web/test/make_timeline_fixture.py").toBe(r.model_version);
    expect(manifest.decoder.code_layers).toBe(r.code_layers);
    const file = (k: "text_encoder" | "word_kv" | "generator_step" | "vq_decoder" | "tokenizer" | "tokenizer_config") => {
      const own = new URL(manifest.files[k].path, residual);
      return readFileSync(existsSync(own) ? own : new URL(manifest.files[k].path, models));
    };
    const tok = new PromptTokenizer(JSON.parse(file("tokenizer").toString()), JSON.parse(file("tokenizer_config").toString()), manifest.text);
    ort.env.wasm.numThreads = 1;
    const open = (k: "text_encoder" | "word_kv" | "generator_step" | "vq_decoder" | "residual_step") => {
      const w = manifest.files[k]!.weights; // a prepared graph: the fixture's own graphs are not, the shared text encoder is
      const own = (path: string) => (existsSync(new URL(path, residual)) ? new URL(path, residual) : new URL(path, models));
      return openGraph(ort, new Uint8Array(readFileSync(own(manifest.files[k]!.path))), w && { entry: w, fp32: fp32Weights(new Uint8Array(readFileSync(own(w.path))), w.blocks) });
    };
    const gen = new MotionGenerator(ort, manifest, tok, { textEncoder: await open("text_encoder"), wordKv: await open("word_kv"), generatorStep: await open("generator_step"), vqDecoder: await open("vq_decoder"), residualStep: await open("residual_step") });
    let features: Float32Array = new Float32Array(0);
    const segs = (await runTimeline(gen, r.segments.map((s) => ({ text: s.text, seconds: s.seconds })), r.seed, { onSegment: (_, m) => (features = m.features) }))!;
    expect(segs.map((s) => s.tokens)).toEqual(r.segments.map((s) => s.codes));
    expect(segs.map((s) => s.residualCodes)).toEqual(r.segments.map((s) => s.residual_codes));
    expect(segs.every((s) => s.residualCodes!.every((row, m) => row.length === 3 && row[0] === s.tokens[m]))).toBe(true);
    expect(segs.map((s) => [s.prefix, s.start, s.end])).toEqual(r.segments.map((s) => [s.prefix, s.start_frame, s.end_frame]));
    const D = manifest.skeleton.feature_dim;
    let worst = 0;
    r.features_sample!.frames.forEach((f, i) => r.features_sample!.values[i].forEach((v, d) => (worst = Math.max(worst, Math.abs(features[f * D + d] - v)))));
    expect(worst).toBeLessThan(1e-4);
  }, 120_000);
});

/** Each segment's attention: one distribution over its pieces per code (per layer and head). */
function attentionRows(segs: SegmentMotion[], LH: number): void {
  for (const s of segs) {
    const N = s.pieces.length;
    expect(s.attention.length).toBe(LH * s.tokens.length * N);
    for (let r = 0; r < LH * s.tokens.length; r++) expect(s.attention.subarray(r * N, (r + 1) * N).reduce((a, b) => a + b, 0)).toBeCloseTo(1, 4);
  }
}
