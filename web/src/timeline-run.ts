// A timeline of prompts, segment by segment (docs/contract.md "Timeline"; Python's
// attt2m.runtime.generate sample_timeline + decode_timeline): segment k continues the last codes
// of the motion so far under its own caption (pipeline.ts sampleSegment, with continuation.ts's
// plan, prefix and seed), is decoded after them and spliced in (continuation.ts spliceSegment),
// and the whole motion's joints are recomputed (with a residual generator: each segment's own
// residual passes over its new codes, with its seed, and the decode reads every layer's rows);
// each segment is handed on as soon as it is ready,
// so playback can start with the first. No worker or DOM code (the unit tests run it in Node).
import type { MotionGenerator } from "./pipeline";
import type { SegmentMotion } from "./protocol";
import { motionJoints } from "./recovery";
import { DECODE_CONTEXT, secondsToCodes, segmentName, segmentPlan, segmentPrefix, segmentSeed, spliceSegment, type SegmentSpec } from "./continuation";

export interface TimelineHooks {
  shouldStop?: () => boolean; // checked between steps and segments: a superseded request stops
  onStep?: (step: number, segment: number) => void;
  /** Segment `segment.index` is ready: the whole motion so far (features (T, D), joints (T, J, 3)). */
  onSegment: (segment: SegmentMotion, motion: { frames: number; features: Float32Array; joints: Float32Array }) => void;
}

/** Per-step attention rows (code k: (nL, H, N)) -> (nL, H, M, N), as a prompt's Motion.attention. */
export function attentionLayout(rows: readonly Float32Array[], nL: number, H: number, N: number): Float32Array {
  const M = rows.length;
  const out = new Float32Array(nL * H * M * N);
  for (let k = 0; k < M; k++) for (let l = 0; l < nL; l++) for (let h = 0; h < H; h++) {
    out.set(rows[k].subarray((l * H + h) * N, (l * H + h + 1) * N), ((l * H + h) * M + k) * N);
  }
  return out;
}

/**
 * Runs a checked timeline (continuation.ts checkTimeline) with `seed`; guidance / temperature
 * null = the manifest's. Calls hooks.onSegment once per segment, in order. -> every segment, or
 * null when superseded. A segment the model ends at once, or a prompt without a word, throws an
 * error that names the segment.
 */
export async function runTimeline(gen: MotionGenerator, specs: readonly SegmentSpec[], seed: number, hooks: TimelineHooks, guidance: number | null = null, temperature: number | null = null): Promise<SegmentMotion[] | null> {
  const mf = gen.manifest;
  const g = mf.generator;
  const gd = guidance ?? mf.sampling.guidance;
  if (!(gd >= 0)) throw new Error(`guidance must be a number >= 0, got ${guidance}`);
  const temp = temperature ?? mf.sampling.temperature;
  if (!(temp > 0 && Number.isFinite(temp))) throw new Error(`the variety (sampling temperature) must be a number > 0, got ${temperature}`);
  const stop = hooks.shouldStop ?? (() => false);
  const D = mf.skeleton.feature_dim;
  const stream: number[] = [];
  const layered: number[][] = []; // with a residual generator: the stream's every-layer rows
  let features: Float32Array | null = null;
  const out: SegmentMotion[] = [];
  for (const [k, spec] of specs.entries()) {
    const named = (e: unknown): Error => new Error(`${segmentName(k, spec.text)}: ${(e as Error).message ?? e}`);
    const e = await gen.encode(spec.text).catch((x: unknown) => Promise.reject(named(x)));
    if (stop()) return null;
    const n = spec.seconds === null ? null : secondsToCodes(spec.seconds, mf.skeleton.fps, g.frames_per_code, g.max_codes);
    const plan = segmentPlan(stream.length, n, g.max_codes, mf.sampling.min_codes);
    const sd = segmentSeed(seed, k);
    const t1 = performance.now();
    const res = await gen.sampleSegment(e, sd, { prefix: segmentPrefix(stream, plan.prefix, g.end_id), minCodes: plan.minCodes, maxCodes: plan.maxCodes }, gd, temp, stop, (i) => hooks.onStep?.(i, k));
    if (res === null || stop()) return null;
    if (res.tokens.length === 0) throw named(new Error(`the model ended at once (seed ${seed}): try another seed or set a length`));
    const rows = await gen.residualCodes(e, sd, res.tokens, stop); // null: no residual generator
    if ((mf.residual !== null && rows === null) || stop()) return null;
    const generateMs = performance.now() - t1;
    const t2 = performance.now();
    const C = Math.min(DECODE_CONTEXT, stream.length);
    const x = await gen.decodeFeatures(rows ? [...layered.slice(layered.length - C), ...rows] : [...stream.slice(stream.length - C), ...res.tokens], e.sentence);
    const s = spliceSegment(features, x, C, res.tokens.length, D);
    features = s.features;
    stream.push(...res.tokens);
    if (rows) layered.push(...rows);
    const T = features.length / D;
    const joints = motionJoints(features, T, D, mf.skeleton); // the whole motion, once per segment
    const seg: SegmentMotion = {
      index: k, text: spec.text, seconds: spec.seconds, seed: sd, prefix: plan.prefix, tokens: res.tokens, residualCodes: rows, start: s.start, end: s.end,
      pieces: e.pieces, truncated: e.truncated, attention: attentionLayout(res.rows, g.n_layer_local, g.n_head, e.pieces.length),
      timings: { encode_ms: e.encodeMs, generate_ms: generateMs, decode_ms: performance.now() - t2 },
    };
    out.push(seg);
    hooks.onSegment(seg, { frames: T, features, joints });
    if (stop()) return null;
  }
  return out;
}
