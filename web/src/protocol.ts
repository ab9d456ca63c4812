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

export type ToWorker = { type: "init"; modelsUrl: string; threads: number } | GenerateRequest; // threads: ORT wasm numThreads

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
  | { type: "superseded"; id: number }
  | { type: "error"; id: number | null; message: string; hint: string };
