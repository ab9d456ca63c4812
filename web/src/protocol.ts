// Messages between the page and the inference worker (src/worker.ts).
import type { Manifest } from "./manifest";

export interface GenerateRequest {
  type: "generate";
  id: number;
  prompts: string[]; // one per view (compare view: 2-4), all with the same seed
  seed: number;
  seeds?: number[]; // a seed per prompt instead (the samples view: one prompt, seeds s..s+3)
  codes: number | null; // fixed number of codes (min = max), null = the model decides
  guidance: number | null; // classifier-free guidance scale, null = the manifest's (1 = none: one batch row, faster)
  temperature: number | null; // the sampling temperature (the app's "variety"), null = the manifest's
}

/** A timeline of prompts (docs/contract.md "Timeline"), answered segment by segment ("segment"). */
export interface TimelineRequest {
  type: "timeline";
  id: number;
  segments: { text: string; seconds: number | null }[]; // checked by the page (continuation.ts checkTimeline); null = the model decides
  seed: number;
  guidance: number | null;
  temperature: number | null;
}

export type ToWorker = { type: "init"; modelsUrl: string; threads: number } | GenerateRequest | TimelineRequest; // threads: ORT wasm numThreads

export interface Motion {
  text: string;
  seed: number;
  guidance: number; // the classifier-free guidance scale it was sampled with (1 = none)
  temperature: number; // the sampling temperature it was sampled with (the app's "variety")
  tokens: number[]; // generated codes (end excluded)
  residualCodes: number[][] | null; // with a residual generator: M rows of 1 + R codes (column 0 = tokens), what the decoder read; else null
  frames: number; // = frames_per_code * tokens.length
  joints: Float32Array; // (frames, J, 3)
  pieces: string[]; // word pieces (CLS/SEP dropped)
  truncated: boolean; // the prompt was cut to max_tokens
  attention: Float32Array; // (n_layer_local, n_head, tokens.length, N): token k over the pieces
  timings: PhaseTimings;
}

/** One segment of a timeline, as it is ready (timeline-run.ts). */
export interface SegmentMotion {
  index: number; // 0-based
  text: string;
  seconds: number | null; // the length asked for; null = the model decided
  seed: number; // its own sampler's seed (continuation.ts segmentSeed)
  prefix: number; // L: codes of the motion before it that it continued (0 = none)
  tokens: number[]; // its new codes
  residualCodes: number[][] | null; // with a residual generator: its every-layer rows (n x (1 + R)), else null
  start: number; // its frames [start, end) of the whole motion
  end: number;
  pieces: string[];
  truncated: boolean;
  attention: Float32Array; // (n_layer_local, n_head, tokens.length, N): its code k over its pieces
  timings: PhaseTimings; // decode_ms: the decode, the splice and the whole motion's joints
}

/** Milliseconds per phase of one generation (performance.now in the worker). */
export interface PhaseTimings {
  encode_ms: number; // tokeniser + text_encoder.onnx
  generate_ms: number; // the step loop (sampler + generator_step.onnx), and the residual passes (residual_step.onnx) when there are
  decode_ms: number; // vq_decoder.onnx + joint recovery
}

export type FromWorker =
  | { type: "manifest"; manifest: Manifest } // read and checked, before the files: the page builds the player meanwhile
  | { type: "progress"; loaded: number; total: number }
  | { type: "ready"; manifest: Manifest; fromCache: boolean; loadMs: number; filesMs: number } // filesMs: manifest + downloads + sha256 (the rest of loadMs opens the sessions)
  | { type: "step"; id: number; prompt: number; step: number }
  | { type: "result"; id: number; motions: Motion[]; ms: number; wasmBytes: number } // wasmBytes: ORT's WebAssembly memory after the run
  // a timeline's segment `segment.index` of `count`, with the whole motion so far (its joints recomputed: docs/contract.md "Timeline")
  | { type: "segment"; id: number; count: number; segment: SegmentMotion; guidance: number; temperature: number; frames: number; joints: Float32Array; ms: number; wasmBytes: number }
  | { type: "superseded"; id: number }
  | { type: "error"; id: number | null; message: string; hint: string };
