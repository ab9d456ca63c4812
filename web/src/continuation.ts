// A timeline of prompts (docs/contract.md "Timeline"; issue #25): the pure rules that the browser
// must share with Python bit for bit (attt2m.models.sample segment_seed / seconds_to_codes /
// segment_plan / sample_timeline, attt2m.runtime.generate check_timeline / decode_timeline).
// No ONNX, DOM or worker code: pipeline.ts runs the segments, the tests check these against
// web/test/fixtures/timeline.json (written by Python).

export const PREFIX_CODES = 12; // a segment continues the last <= 12 codes (2.4 s) of the motion so far
export const MAX_SEGMENTS = 8;
export const MIN_SECONDS = 0.4;
export const MAX_SECONDS = 9.8;
export const SEED_STEP = 0x9e3779b9n; // segment k samples with seed + k * SEED_STEP (mod 2^32)
export const DECODE_CONTEXT = 12; // codes of the motion so far that a segment's decode reads first
export const REPLACE_FRAMES = 16; // frames before a boundary that the next segment's decode replaces
export const BLEND_FRAMES = 8; // frames before those that fade into it
/** Frames before a boundary that the segment after it may still change: playback waits before them. */
export const REWRITTEN_FRAMES = REPLACE_FRAMES + BLEND_FRAMES;

/** One segment as typed: its prompt and its length, seconds or null (the model decides). */
export interface SegmentSpec {
  text: string;
  seconds: number | null;
}

/** The Mulberry32 seed of segment k (0-based): the seed itself for segment 0 (a one-segment
 * timeline is today's prompt), else (seed + k * 0x9E3779B9) mod 2^32. */
export function segmentSeed(seed: number | bigint, k: number): number {
  return Number(BigInt.asUintN(32, BigInt(seed) + BigInt(k) * SEED_STEP));
}

/** A length in seconds -> codes: floor(seconds * fps / frames_per_code + 0.5) within 1..maxCodes
 * (Python's seconds_to_codes; the same as Math.round for these lengths). */
export function secondsToCodes(seconds: number, fps: number, framesPerCode: number, maxCodes: number): number {
  return Math.max(1, Math.min(maxCodes, Math.floor((seconds * fps) / framesPerCode + 0.5)));
}

export interface SegmentPlan {
  prefix: number; // L: the last L codes of the stream (then end) are prefilled; 0 = none
  minCodes: number;
  maxCodes: number; // the new segment's codes: minCodes..maxCodes
}

/** How a segment samples after `streamLen` codes of the segments before it (Python's
 * segment_plan): L = min(PREFIX_CODES, streamLen, maxCodes - 1 - n) (n = codes, or 1 when the
 * model decides), 0 when below 1; a fixed length samples n..n codes, else
 * min(minCodes, m)..m with m = maxCodes - (L + 1 when L > 0). */
export function segmentPlan(streamLen: number, codes: number | null, maxCodes: number, minCodes: number): SegmentPlan {
  const n = codes ?? 1;
  if (!(Number.isInteger(n) && n >= 1 && n <= maxCodes)) throw new Error(`segmentPlan: ${n} codes outside 1..${maxCodes}`);
  const L = Math.max(0, Math.min(PREFIX_CODES, streamLen, maxCodes - 1 - n));
  if (codes !== null) return { prefix: L, minCodes: n, maxCodes: n };
  const hi = maxCodes - (L ? L + 1 : 0);
  return { prefix: L, minCodes: Math.min(minCodes, hi), maxCodes: hi };
}

/** The codes the generator is prefilled with: the stream's last L codes, then the end token (the
 * motion before ended there); L = 0: none (the segment starts afresh). */
export function segmentPrefix(stream: readonly number[], L: number, endId: number): number[] {
  return L > 0 ? [...stream.slice(stream.length - L), endId] : [];
}

/**
 * Splices segment k's decode into the motion so far (Python's decode_timeline, one step).
 * `motion`: the features so far (T, D), null for segment 0; `x`: the decoder's features of the
 * last C codes of the motion so far followed by the segment's own codes ((C + n) fpc frames, D);
 * C: those context codes. With F = the context's frames, r = min(16, F), w = min(8, F - r):
 * frames T-r..T-1 become x[F-r..F-1]; frames T-r-w+j become fround((1 - a) old + a x[F-r-w+j]),
 * a = (j + 1) / (w + 1); then x[F..] is appended. -> the new features ((T + n fpc), D) and the
 * segment's frames [start, end).
 */
export function spliceSegment(motion: Float32Array | null, x: Float32Array, C: number, codes: number, D: number): { features: Float32Array; start: number; end: number } {
  const X = x.length / D;
  if (!Number.isInteger(X) || X % (C + codes) !== 0) throw new Error(`spliceSegment: ${x.length} values are not (C + n) codes of frames of ${D}`);
  const F = (X / (C + codes)) * C; // the context's frames
  const T = motion ? motion.length / D : 0;
  if (F > T) throw new Error(`spliceSegment: ${F} frames of context, but the motion so far has ${T}`);
  const out = new Float32Array((T + X - F) * D);
  if (motion) out.set(motion);
  if (motion) {
    const r = Math.min(REPLACE_FRAMES, F);
    const w = Math.min(BLEND_FRAMES, F - r);
    out.set(x.subarray((F - r) * D, F * D), (T - r) * D);
    for (let j = 0; j < w; j++) {
      const a = (j + 1) / (w + 1);
      const o = (T - r - w + j) * D;
      const s = (F - r - w + j) * D;
      for (let d = 0; d < D; d++) out[o + d] = Math.fround((1 - a) * out[o + d] + a * x[s + d]);
    }
  }
  out.set(x.subarray(F * D), T * D);
  return { features: out, start: T, end: T + X - F };
}

/** A length as typed in the timeline panel or the link: "" / "auto" = the model decides. */
export function parseSeconds(s: string): number | null | "bad" {
  const t = s.trim();
  if (t === "" || t.toLowerCase() === "auto") return null;
  if (!/^[+-]?(\d+\.?\d*|\.\d+)(e[+-]?\d+)?$/i.test(t)) return "bad";
  return Number(t);
}

/** One problem of a timeline; `segment`: the 0-based segment it names (null: the whole timeline). */
export interface TimelineProblem {
  segment: number | null;
  message: string;
}

/** A segment as the messages name it: "segment 2 (“jumps in place”)". */
export function segmentName(k: number, text: string): string {
  const t = text.trim();
  return `segment ${k + 1}${t ? ` (“${t.length > 40 ? t.slice(0, 39) + "…" : t}”)` : ""}`;
}

/**
 * Every problem of a timeline as typed (Python's check_timeline; lengths as strings, as typed):
 * more than MAX_SEGMENTS segments, an empty segment, a length that is not a number or outside
 * MIN_SECONDS..MAX_SECONDS. Each names its segment, 1-based, with its prompt. [] = valid.
 */
export function checkTimeline(segments: readonly { text: string; length: string }[]): TimelineProblem[] {
  const bad: TimelineProblem[] = [];
  if (segments.length === 0) bad.push({ segment: null, message: "a timeline needs at least one segment" });
  if (segments.length > MAX_SEGMENTS) {
    const over = segments.length - MAX_SEGMENTS;
    bad.push({ segment: MAX_SEGMENTS, message: `${segments.length} segments: a timeline holds at most ${MAX_SEGMENTS} (about 60 s); remove ${over} from ${segmentName(MAX_SEGMENTS, segments[MAX_SEGMENTS].text)} on` });
  }
  segments.forEach((s, k) => {
    if (!s.text.trim()) bad.push({ segment: k, message: `${segmentName(k, s.text)} is empty: type what the figure does` });
    const v = parseSeconds(s.length);
    const shown = s.length.trim().slice(0, 20);
    if (v === "bad") bad.push({ segment: k, message: `${segmentName(k, s.text)}: length “${shown}” is not a number of seconds (e.g. 2.0; empty: the model decides)` });
    else if (v !== null && !(Number.isFinite(v) && v >= MIN_SECONDS && v <= MAX_SECONDS)) {
      bad.push({ segment: k, message: `${segmentName(k, s.text)}: length ${shown} s is outside ${MIN_SECONDS}-${MAX_SECONDS} s` });
    }
  });
  return bad;
}

/** A valid timeline as typed -> its segments (checkTimeline first). */
export function toSpecs(segments: readonly { text: string; length: string }[]): SegmentSpec[] {
  return segments.map((s) => {
    const v = parseSeconds(s.length);
    if (v === "bad") throw new Error(`toSpecs: length “${s.length}” is not a number`);
    return { text: s.text, seconds: v };
  });
}

/** Which segment holds frame f (segments' [start, end) frames tile the motion): its index, or -1. */
export function segmentAt(bounds: readonly { start: number; end: number }[], f: number): number {
  for (let k = 0; k < bounds.length; k++) if (f < bounds[k].end) return f >= bounds[k].start ? k : -1;
  return bounds.length ? bounds.length - 1 : -1;
}

/** While more segments are coming: the last frame playback may reach, since the next segment
 * rewrites the REWRITTEN_FRAMES frames before its boundary. */
export function finalFrames(frames: number): number {
  return Math.max(0, frames - REWRITTEN_FRAMES);
}
