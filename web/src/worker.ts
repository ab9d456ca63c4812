// Inference worker: loads the model files (src/loader.ts), then for each request tokenises,
// encodes the text, samples codes step by step with the KV-cache generator (src/sampler.ts),
// decodes them to features and recovers joints (src/recovery.ts). A newer request supersedes the
// one in flight: the running loop notices between steps and stops.
import * as ort from "onnxruntime-web/wasm";
import ortWasmUrl from "onnxruntime-web/ort-wasm-simd-threaded.wasm?url";
import ortMjsUrl from "onnxruntime-web/ort-wasm-simd-threaded.mjs?url";
import { FILE_KEYS, parseManifest, ManifestError, type FileKey, type Manifest } from "./manifest";
import { loadFile, LoadError } from "./loader";
import { PromptTokenizer } from "./text";
import { sampleTokens } from "./sampler";
import { recoverJoints } from "./recovery";
import type { FromWorker, GenerateRequest, Motion, ToWorker } from "./protocol";

interface Model {
  manifest: Manifest;
  tokenizer: PromptTokenizer;
  textEncoder: ort.InferenceSession;
  generator: ort.InferenceSession;
  decoder: ort.InferenceSession;
}

const post = (m: FromWorker, transfer: Transferable[] = []): void => (self as unknown as Worker).postMessage(m, transfer);

let model: Model | null = null;
let latest = -1; // id of the newest request
let pending: GenerateRequest | null = null;
let running = false;

async function init(modelsUrl: string): Promise<void> {
  const t0 = performance.now();
  if (typeof WebAssembly !== "object") {
    throw new LoadError("this browser has no WebAssembly", "Use a current Chrome, Edge, Firefox or Safari with WebAssembly enabled.");
  }
  const base = new URL(modelsUrl, self.location.href);
  let res: Response;
  try {
    res = await fetch(new URL("manifest.json", base), { cache: "no-cache" });
  } catch (e) {
    throw new LoadError(`could not fetch models/manifest.json: ${(e as Error).message}`, "Check that the server is running (npm run demo) and reload.");
  }
  if (!res.ok) {
    throw new LoadError(`models/manifest.json could not be loaded (HTTP ${res.status})`, "No model is exported yet: run the ONNX export (see README) so public/models/ holds manifest.json and the model files, then rebuild.");
  }
  let manifest: Manifest;
  try {
    manifest = parseManifest(await res.json());
  } catch (e) {
    if (e instanceof ManifestError) throw new LoadError(e.message, "The manifest does not match what this app reads (docs/contract.md): re-run the ONNX export.");
    throw new LoadError(`models/manifest.json is not valid JSON: ${(e as Error).message}`, "Re-run the ONNX export.");
  }
  const keys = FILE_KEYS.filter((k) => k !== "golden");
  const total = keys.reduce((s, k) => s + manifest.files[k].bytes, 0);
  const loaded: Record<string, number> = {};
  let allCached = true;
  const data = {} as Record<FileKey, ArrayBuffer>;
  const abort = new AbortController(); // the first failure stops the other downloads
  await Promise.all(
    keys.map(async (k) => {
      const r = await loadFile(base, manifest.files[k], abort.signal, (n) => {
        loaded[k] = n;
        post({ type: "progress", loaded: Object.values(loaded).reduce((a, b) => a + b, 0), total });
      });
      data[k] = r.data;
      allCached &&= r.fromCache;
    }),
  ).catch((e: unknown) => {
    abort.abort();
    throw e;
  });
  const dec = new TextDecoder();
  let tokenizer: PromptTokenizer;
  try {
    tokenizer = new PromptTokenizer(JSON.parse(dec.decode(data.tokenizer)), JSON.parse(dec.decode(data.tokenizer_config)), manifest.text);
  } catch (e) {
    throw new LoadError(`the tokenizer files could not be read: ${(e as Error).message}`, "Re-run the ONNX export.");
  }
  ort.env.wasm.wasmPaths = { mjs: ortMjsUrl, wasm: ortWasmUrl };
  ort.env.wasm.numThreads = 1; // measured: threads do not help step-by-step decoding on small CPUs
  const open = async (k: FileKey): Promise<ort.InferenceSession> => {
    try {
      return await ort.InferenceSession.create(new Uint8Array(data[k]), { executionProviders: ["wasm"], graphOptimizationLevel: "all" });
    } catch (e) {
      throw new LoadError(`onnxruntime could not open ${manifest.files[k].path}: ${(e as Error).message ?? e}`, "WebAssembly may be blocked, or the file is not a valid ONNX model: re-run the export and reload.");
    }
  };
  model = { manifest, tokenizer, textEncoder: await open("text_encoder"), generator: await open("generator_step"), decoder: await open("vq_decoder") };
  post({ type: "ready", manifest, fromCache: allCached, loadMs: performance.now() - t0 });
}

function f32(t: ort.Tensor): Float32Array {
  return t.data as Float32Array;
}

/** One prompt -> one motion; null when superseded. */
async function generateOne(m: Model, req: GenerateRequest, index: number): Promise<Motion | null> {
  const { manifest: mf, tokenizer } = m;
  const text = req.prompts[index];
  const enc = tokenizer.encode(text);
  const N = enc.pieces.length;
  if (N === 0) throw new Error("the prompt has no words the tokenizer can read");
  const L = enc.ids.length;
  const te = await m.textEncoder.run({
    input_ids: new ort.Tensor("int64", BigInt64Array.from(enc.ids, BigInt), [1, L]),
    attention_mask: new ort.Tensor("int64", new BigInt64Array(L).fill(1n), [1, L]),
  });
  const E = mf.text.dim;
  const sentence = new ort.Tensor("float32", f32(te.sentence_feature).slice(0, E), [1, E]);
  const words = new ort.Tensor("float32", f32(te.word_features).slice(E, E * (L - 1)), [1, N, E]);
  const wordMask = new ort.Tensor("float32", new Float32Array(N).fill(1), [1, N]);

  const g = mf.generator;
  const [nG, nL, H, Dh] = [g.n_layer_global, g.n_layer_local, g.n_head, g.head_dim];
  let pastKey: ort.Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
  let pastValue: ort.Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
  const attentionRows: Float32Array[] = []; // cross_attention of position p >= 1 (code p-1 over the words)
  const runStep = async (i: number, codes: readonly number[]): Promise<Float32Array> => {
    const out = await m.generator.run({
      code: new ort.Tensor("int64", BigInt64Array.of(BigInt(i === 0 ? 0 : codes[i - 1])), [1, 1]),
      position: new ort.Tensor("int64", BigInt64Array.of(BigInt(i)), [1]),
      sentence,
      words,
      word_mask: wordMask,
      past_key: pastKey,
      past_value: pastValue,
    });
    pastKey.dispose();
    pastValue.dispose();
    pastKey = out.present_key;
    pastValue = out.present_value;
    if (i > 0) attentionRows.push(f32(out.cross_attention).slice());
    post({ type: "step", id: req.id, prompt: index, step: i });
    return f32(out.logits);
  };
  const maxCodes = req.codes ?? g.max_codes;
  const minCodes = req.codes ?? mf.sampling.min_codes;
  const tokens = await sampleTokens(
    req.seed,
    runStep,
    { endId: g.end_id, minCodes, maxCodes, temperature: mf.sampling.temperature, topK: mf.sampling.top_k },
    () => latest !== req.id,
  );
  if (tokens === null) return null;
  const M = tokens.length;
  if (M === 0) throw new Error("the model produced no motion codes");
  if (attentionRows.length < M && M <= g.max_codes) {
    // stopped by the length limit: the last code still attends to the words at position M
    try {
      await runStep(M, tokens);
    } catch {
      attentionRows.push(new Float32Array(nL * H * N));
    }
  }
  if (latest !== req.id) return null;
  const dec = await m.decoder.run({ codes: new ort.Tensor("int64", BigInt64Array.from(tokens, BigInt), [1, M]) });
  const feats = f32(dec.features);
  const D = mf.skeleton.feature_dim;
  const T = feats.length / D;
  const joints = recoverJoints(feats, T, D, mf.skeleton.n_joints);
  // (M, nL, H, N) -> (nL, H, M, N)
  const attention = new Float32Array(nL * H * M * N);
  for (let k = 0; k < M; k++) {
    const row = attentionRows[k];
    for (let l = 0; l < nL; l++) for (let h = 0; h < H; h++) {
      attention.set(row.subarray((l * H + h) * N, (l * H + h + 1) * N), ((l * H + h) * M + k) * N);
    }
  }
  return { text, seed: req.seed, tokens, frames: T, joints, pieces: enc.pieces, truncated: enc.truncated, attention };
}

async function pump(): Promise<void> {
  if (running) return;
  running = true;
  while (pending) {
    const req = pending;
    pending = null;
    const t0 = performance.now();
    try {
      if (!model) throw new Error("the model is not loaded yet");
      const motions: Motion[] = [];
      for (let k = 0; k < req.prompts.length; k++) {
        const mo = await generateOne(model, req, k);
        if (!mo) break;
        motions.push(mo);
      }
      if (motions.length < req.prompts.length || latest !== req.id) post({ type: "superseded", id: req.id });
      else post({ type: "result", id: req.id, motions, ms: performance.now() - t0 }, motions.flatMap((mo) => [mo.joints.buffer, mo.attention.buffer]));
    } catch (e) {
      post({ type: "error", id: req.id, message: (e as Error).message ?? String(e), hint: "" });
    }
  }
  running = false;
}

self.onmessage = (ev: MessageEvent<ToWorker>): void => {
  const msg = ev.data;
  if (msg.type === "init") {
    init(msg.modelsUrl).catch((e: unknown) => {
      const err = e instanceof LoadError ? e : new LoadError(String((e as Error).message ?? e), "Reload the page; if it persists, re-run the ONNX export.");
      post({ type: "error", id: null, message: err.message, hint: err.hint });
    });
  } else if (msg.type === "generate") {
    latest = msg.id;
    pending = msg;
    void pump();
  }
};
