// public/models/manifest.json: the only contract between the Python export and the web app
// (docs/contract.md "manifest.json"). Its definition is the JSON Schema
// python/attt2m/manifest.schema.json: the `Manifest` type below is tested against it
// (web/test/manifest-schema.test.ts). Every field the app uses is checked here, so a bad or
// stale manifest fails with the field's name instead of somewhere deep in inference, and a manifest
// of another version is refused as such.

/** The manifest version this app reads (the schema's `version.const`; docs/contract.md "Versions"). */
export const MANIFEST_VERSION = 10;

import type { Rig } from "./kinematics";
import { blockBytes, type GraphWeights, type WeightsBlock } from "./prepared";

export interface FileEntry {
  path: string;
  bytes: number;
  sha256: string;
}

/** A graph's file; with `weights` a prepared graph (src/prepared.ts). */
export interface GraphEntry extends FileEntry {
  weights?: GraphWeights;
}

/** The graph files (residual_step only with a residual generator, generator_prefill optional), in the
 * order the worker reads their sessions back. */
export const GRAPH_KEYS = ["text_encoder", "word_kv", "generator_step", "vq_decoder", "residual_step", "generator_prefill"] as const;
export type GraphKey = (typeof GRAPH_KEYS)[number];
export type FileKey = GraphKey | "tokenizer" | "tokenizer_config" | "golden";
export const isGraphKey = (k: FileKey): k is GraphKey => (GRAPH_KEYS as readonly string[]).includes(k);

/** residual_step.onnx's inputs (docs/contract.md "Residual codes"): words / word_mask only with word attention. */
export type ResidualInputs = ["codes", "layer", "sentence", "words", "word_mask", "code_mask"] | ["codes", "layer", "sentence", "code_mask"];

/** The residual generator: R passes over the base codes, each writing one residual layer (pipeline.ts). */
export interface Residual {
  layers: number; // R = decoder.code_layers - 1
  codebook_size: number; // K_res: logits per position
  d_model: number;
  n_layer: number;
  n_head: number;
  word_attention: boolean;
  inputs: ResidualInputs;
  /** training's share of empty captions (guidance != 1 needs > 0); the app does not read it */
  cond_drop: number;
  /** one Mulberry32 stream per motion, state (seed mod 2^32) XOR seed_xor; temperature 0 = argmax */
  sampling: { rng: "mulberry32"; seed_xor: 2147483648; temperature: number; top_k: number; guidance: number };
}

export interface Manifest {
  format: "attt2m-manifest";
  version: typeof MANIFEST_VERSION;
  model_version: string;
  created: string;
  skeleton: {
    name: "t2m" | "kit";
    fps: number;
    n_joints: number;
    feature_dim: number;
    joint_names: string[];
    parents: number[];
    kinematic_chain: number[][];
    feet_left: number[];
    feet_right: number[];
    grounding: Grounding;
    /** the rigid skeleton and the foot lock (kinematics.ts); null: recovery and grounding only */
    rig: Rig | null;
  };
  normalisation: { mean: number[]; std: number[]; applied_in_decoder: true };
  text: {
    max_tokens: number;
    dim: number;
    cls_id: number;
    sep_id: number;
    pad_id: number;
    unk_id: number;
    lowercase: boolean;
    vocabulary?: string[]; // the training captions' word forms (absent: the export was not told them)
    files: { tokenizer: string; tokenizer_config: string };
  };
  generator: {
    codebook_size: number;
    end_id: number;
    pad_id: number;
    max_codes: number;
    frames_per_code: number;
    n_layer_global: number;
    n_layer_local: number;
    n_head: number;
    head_dim: number;
    d_model: number;
    /** training's share of empty captions (guidance != 1 needs > 0); the app does not read it */
    cond_drop: number;
  };
  /** vq_decoder.onnx's inputs: codes, and the prompt's sentence feature when the decoder reads it;
   * code_layers 1: codes [1, M], else [1, M, L] for L in 1..code_layers (the residual layers too). */
  decoder: { inputs: ["codes"] | ["codes", "sentence"]; reads_sentence: boolean; code_layers: number };
  sampling: { rng: "mulberry32"; temperature: number; top_k: number; min_codes: number; guidance: number };
  /** the residual generator, null: none (the decoder reads the base codes) */
  residual: Residual | null;
  /** golden.json is optional (only the tests read it); residual_step exactly when residual is not null;
   * generator_prefill optional (a timeline segment's prefix in one run; without it, stepped). */
  files: Record<"text_encoder" | "word_kv" | "generator_step" | "vq_decoder", GraphEntry> & Record<"tokenizer" | "tokenizer_config", FileEntry> & { generator_prefill?: GraphEntry; residual_step?: GraphEntry; golden?: FileEntry };
  training_data: string;
  /** `attt2m evaluate`'s results.json, as it is; null when the export had none. */
  evaluation: Record<string, unknown> | null;
  /** weight storage per graph, for people; the app does not read it */
  precision: { text_encoder: string; word_kv: string; generator_step: string; generator_prefill?: string; vq_decoder: string; residual_step?: string };
}

/** Parameters of the foot grounding after joint recovery (recovery.ts `groundFeet`). */
export interface Grounding {
  contact_dims: number[]; // the 4 foot-contact feature dims
  foot_joints: number[]; // the joint of each contact dim
  contact_threshold: number;
  gate: number; // a contact counts within this height of the floor
  floor_quantile: number; // the floor: this quantile of the lowest foot height per frame
}

export class ManifestError extends Error {
  override name = "ManifestError";
}

type Json = unknown;

function at(obj: Json, path: string): Json {
  let cur: Json = obj;
  for (const key of path.split(".")) {
    if (cur === null || typeof cur !== "object" || !(key in (cur as Record<string, Json>))) {
      throw new ManifestError(`manifest.json: missing field "${path}"`);
    }
    cur = (cur as Record<string, Json>)[key];
  }
  return cur;
}

function int(obj: Json, path: string, min = 0): number {
  const v = at(obj, path);
  if (typeof v !== "number" || !Number.isInteger(v) || v < min) {
    throw new ManifestError(`manifest.json: "${path}" must be an integer >= ${min}, got ${JSON.stringify(v)}`);
  }
  return v;
}

function num(obj: Json, path: string): number {
  const v = at(obj, path);
  if (typeof v !== "number" || !Number.isFinite(v)) {
    throw new ManifestError(`manifest.json: "${path}" must be a number, got ${JSON.stringify(v)}`);
  }
  return v;
}

function str(obj: Json, path: string): string {
  const v = at(obj, path);
  if (typeof v !== "string" || v.length === 0) {
    throw new ManifestError(`manifest.json: "${path}" must be a non-empty string, got ${JSON.stringify(v)}`);
  }
  return v;
}

function numArray(obj: Json, path: string, length?: number): number[] {
  const v = at(obj, path);
  if (!Array.isArray(v) || v.some((x) => typeof x !== "number" || !Number.isFinite(x))) {
    throw new ManifestError(`manifest.json: "${path}" must be an array of numbers`);
  }
  if (length !== undefined && v.length !== length) {
    throw new ManifestError(`manifest.json: "${path}" has ${v.length} entries, expected ${length}`);
  }
  return v as number[];
}

export const FILE_KEYS: readonly FileKey[] = ["text_encoder", "word_kv", "generator_step", "generator_prefill", "vq_decoder", "residual_step", "tokenizer", "tokenizer_config", "golden"];

/** The files the app loads for this manifest: every one but golden.json, residual_step.onnx only with a
 * residual generator, generator_prefill.onnx when the manifest has it. */
export function appFiles(m: Manifest): Exclude<FileKey, "golden">[] {
  return FILE_KEYS.filter((k): k is Exclude<FileKey, "golden"> => k !== "golden" && (k !== "residual_step" || m.residual !== null) && (k !== "generator_prefill" || m.files.generator_prefill !== undefined));
}

/** Validates a parsed manifest.json; throws ManifestError naming the first bad field. */
export function parseManifest(m: Json): Manifest {
  if (at(m, "format") !== "attt2m-manifest") {
    throw new ManifestError(`manifest.json: "format" must be "attt2m-manifest", got ${JSON.stringify(at(m, "format"))}`);
  }
  const version = at(m, "version");
  if (version !== MANIFEST_VERSION) {
    const how = typeof version === "number" && version > MANIFEST_VERSION
      ? "it is newer than this app: update the app"
      : "it is an older export: re-run the ONNX export (attt2m export)";
    throw new ManifestError(`manifest.json is version ${JSON.stringify(version)}: this app reads version ${MANIFEST_VERSION} only (${how}; docs/contract.md "Versions")`);
  }
  const J = int(m, "skeleton.n_joints", 2);
  const D = int(m, "skeleton.feature_dim", 4 + 3 * (J - 1));
  if (num(m, "skeleton.fps") <= 0) throw new ManifestError(`manifest.json: "skeleton.fps" must be > 0`);
  const names = at(m, "skeleton.joint_names");
  if (!Array.isArray(names) || names.length !== J) {
    throw new ManifestError(`manifest.json: "skeleton.joint_names" must list ${J} names`);
  }
  const parents = numArray(m, "skeleton.parents", J);
  parents.forEach((p, j) => {
    if (j === 0 ? p !== -1 : !(Number.isInteger(p) && p >= 0 && p < j)) {
      throw new ManifestError(`manifest.json: "skeleton.parents[${j}]" = ${p} is not a valid parent`);
    }
  });
  const dims = numArray(m, "skeleton.grounding.contact_dims");
  const feet = numArray(m, "skeleton.grounding.foot_joints", dims.length);
  if (dims.some((d) => !Number.isInteger(d) || d < 0 || d >= D)) {
    throw new ManifestError(`manifest.json: "skeleton.grounding.contact_dims" must be feature dims below ${D}`);
  }
  if (feet.some((j) => !Number.isInteger(j) || j < 0 || j >= J)) {
    throw new ManifestError(`manifest.json: "skeleton.grounding.foot_joints" must be joints below ${J}`);
  }
  num(m, "skeleton.grounding.contact_threshold");
  if (num(m, "skeleton.grounding.gate") < 0) throw new ManifestError(`manifest.json: "skeleton.grounding.gate" must be >= 0`);
  const q = num(m, "skeleton.grounding.floor_quantile");
  if (q < 0 || q > 1) throw new ManifestError(`manifest.json: "skeleton.grounding.floor_quantile" must be in [0, 1]`);
  const rig = at(m, "skeleton.rig");
  if (rig !== null) {
    const offsets = at(m, "skeleton.rig.rest_offsets");
    if (!Array.isArray(offsets) || offsets.length !== J) throw new ManifestError(`manifest.json: "skeleton.rig.rest_offsets" must list ${J} offsets`);
    offsets.forEach((_, j) => numArray(m, `skeleton.rig.rest_offsets.${j}`, 3));
    const joints = (path: string, n: number): void => {
      const v = at(m, path);
      if (!Array.isArray(v)) throw new ManifestError(`manifest.json: "${path}" must be a list`);
      v.forEach((_, i) => {
        if (numArray(m, `${path}.${i}`, n).some((j) => !Number.isInteger(j) || j < 0 || j >= J)) {
          throw new ManifestError(`manifest.json: "${path}.${i}" must list ${n} joints below ${J}`);
        }
      });
    };
    joints("skeleton.rig.frames", 5);
    joints("skeleton.rig.legs", 4);
    for (const leg of at(m, "skeleton.rig.legs") as number[][]) {
      if (!leg.slice(2).every((j) => feet.includes(j))) throw new ManifestError(`manifest.json: "skeleton.rig.legs": each ankle and toe must be in grounding.foot_joints`);
    }
    int(m, "skeleton.rig.blend_frames");
    int(m, "skeleton.rig.blend_height_frames");
    if (num(m, "skeleton.rig.hold_height") < 0 || num(m, "skeleton.rig.hold_radius") < 0) throw new ManifestError(`manifest.json: "skeleton.rig.hold_height" and "hold_radius" must be >= 0`);
    if (numArray(m, "skeleton.rig.smoothing").length % 2 !== 1) throw new ManifestError(`manifest.json: "skeleton.rig.smoothing" must have an odd number of weights`);
  }
  if (at(m, "normalisation.applied_in_decoder") !== true) {
    throw new ManifestError(`manifest.json: "normalisation.applied_in_decoder" must be true (vq_decoder.onnx de-normalises; the app does not)`);
  }
  numArray(m, "normalisation.mean", D);
  numArray(m, "normalisation.std", D);
  for (const k of ["max_tokens", "dim", "cls_id", "sep_id", "pad_id", "unk_id"]) int(m, `text.${k}`);
  if (int(m, "text.max_tokens", 3) > 512) throw new ManifestError(`manifest.json: "text.max_tokens" is implausibly large`);
  const vocab = (at(m, "text") as Record<string, Json>).vocabulary; // optional
  if (vocab !== undefined && !(Array.isArray(vocab) && vocab.every((w) => typeof w === "string" && w.length > 0))) {
    throw new ManifestError(`manifest.json: "text.vocabulary" must be a list of words`);
  }
  const K = int(m, "generator.codebook_size", 1);
  if (int(m, "generator.end_id") !== K) {
    throw new ManifestError(`manifest.json: "generator.end_id" must equal codebook_size (${K})`);
  }
  int(m, "generator.pad_id");
  int(m, "generator.max_codes", 1);
  int(m, "generator.frames_per_code", 1);
  for (const k of ["n_layer_global", "n_layer_local", "n_head", "head_dim"]) int(m, `generator.${k}`, 1);
  const reads = at(m, "decoder.reads_sentence");
  if (typeof reads !== "boolean") throw new ManifestError(`manifest.json: "decoder.reads_sentence" must be true or false`);
  const inputs = at(m, "decoder.inputs");
  const want = reads ? ["codes", "sentence"] : ["codes"];
  if (JSON.stringify(inputs) !== JSON.stringify(want)) {
    throw new ManifestError(`manifest.json: "decoder.inputs" must be ${JSON.stringify(want)}, got ${JSON.stringify(inputs)}`);
  }
  if (at(m, "sampling.rng") !== "mulberry32") {
    throw new ManifestError(`manifest.json: "sampling.rng" must be "mulberry32", got ${JSON.stringify(at(m, "sampling.rng"))}`);
  }
  if (num(m, "sampling.temperature") <= 0) throw new ManifestError(`manifest.json: "sampling.temperature" must be > 0`);
  int(m, "sampling.top_k");
  int(m, "sampling.min_codes");
  if (num(m, "sampling.guidance") < 0) throw new ManifestError(`manifest.json: "sampling.guidance" must be >= 0 (1 = no guidance)`);
  const L = int(m, "decoder.code_layers", 1);
  const res = at(m, "residual");
  if (res === null) {
    if (L !== 1) throw new ManifestError(`manifest.json: "decoder.code_layers" must be 1 without a residual generator (residual is null), got ${L}`);
    if ("residual_step" in (at(m, "files") as object)) throw new ManifestError(`manifest.json: "files.residual_step" is there, but residual is null`);
  } else {
    const R = int(m, "residual.layers", 1);
    if (L !== R + 1) throw new ManifestError(`manifest.json: "decoder.code_layers" must equal residual.layers + 1 = ${R + 1}, got ${L}`);
    int(m, "residual.codebook_size", 1);
    const wa = at(m, "residual.word_attention");
    if (typeof wa !== "boolean") throw new ManifestError(`manifest.json: "residual.word_attention" must be true or false`);
    const want = wa ? ["codes", "layer", "sentence", "words", "word_mask", "code_mask"] : ["codes", "layer", "sentence", "code_mask"];
    if (JSON.stringify(at(m, "residual.inputs")) !== JSON.stringify(want)) {
      throw new ManifestError(`manifest.json: "residual.inputs" must be ${JSON.stringify(want)}, got ${JSON.stringify(at(m, "residual.inputs"))}`);
    }
    if (at(m, "residual.sampling.rng") !== "mulberry32") throw new ManifestError(`manifest.json: "residual.sampling.rng" must be "mulberry32", got ${JSON.stringify(at(m, "residual.sampling.rng"))}`);
    if (at(m, "residual.sampling.seed_xor") !== 0x80000000) throw new ManifestError(`manifest.json: "residual.sampling.seed_xor" must be 2147483648, got ${JSON.stringify(at(m, "residual.sampling.seed_xor"))}`);
    if (num(m, "residual.sampling.temperature") < 0) throw new ManifestError(`manifest.json: "residual.sampling.temperature" must be >= 0 (0 = argmax)`);
    int(m, "residual.sampling.top_k");
    if (num(m, "residual.sampling.guidance") < 0) throw new ManifestError(`manifest.json: "residual.sampling.guidance" must be >= 0 (1 = no guidance)`);
  }
  for (const key of FILE_KEYS) {
    if (key === "golden") continue; // optional at run time: only the tests read it
    if (key === "residual_step" && res === null) continue;
    if (key === "generator_prefill" && !("generator_prefill" in (at(m, "files") as object))) continue;
    str(m, `files.${key}.path`);
    int(m, `files.${key}.bytes`, 1);
    const h = str(m, `files.${key}.sha256`);
    if (!/^[0-9a-f]{64}$/.test(h)) throw new ManifestError(`manifest.json: "files.${key}.sha256" is not a sha256 hex digest`);
    if ("weights" in (at(m, `files.${key}`) as object)) checkWeights(m, key);
  }
  return m as Manifest;
}


/** A prepared graph's `weights` entry (src/prepared.ts): its file and blocks. */
function checkWeights(m: Json, key: FileKey): void {
  const w = `files.${key}.weights`;
  if (!isGraphKey(key)) throw new ManifestError(`manifest.json: "${w}": only a graph has weights`);
  str(m, `${w}.path`);
  str(m, `${w}.external`);
  const bytes = int(m, `${w}.bytes`, 0);
  if (!/^[0-9a-f]{64}$/.test(str(m, `${w}.sha256`))) throw new ManifestError(`manifest.json: "${w}.sha256" is not a sha256 hex digest`);
  const blocks = at(m, `${w}.blocks`);
  if (!Array.isArray(blocks)) throw new ManifestError(`manifest.json: "${w}.blocks" must be a list`);
  let need = 0;
  blocks.forEach((b, i) => {
    const { kind, shape } = b !== null && typeof b === "object" && !Array.isArray(b) ? b : {};
    const ok = (kind === "i8" || kind === "f16") && Array.isArray(shape) && shape.length === (kind === "i8" ? 3 : 1) && shape.every((x) => Number.isInteger(x) && (x as number) >= 1);
    if (!ok) throw new ManifestError(`manifest.json: "${w}.blocks[${i}]" must be {kind: "i8", shape: [A, B, C]} or {kind: "f16", shape: [n]} with whole numbers >= 1, got ${JSON.stringify(b)}`);
    need += blockBytes(b as unknown as WeightsBlock);
  });
  if (need !== bytes) throw new ManifestError(`manifest.json: "${w}.blocks" need ${need} bytes, "${w}.bytes" says ${bytes}`);
}
