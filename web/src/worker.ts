// Inference worker: loads and verifies the model files (src/loader.ts), opens the four graphs (five
// with a residual generator: residual_step.onnx) in onnxruntime-web (WASM; prepared graphs with their
// weights rebuilt on src/rebuild-worker.ts, src/prepared.ts) and runs requests through
// src/pipeline.ts; a timeline's prefill graph (generator_prefill.onnx, when the manifest has it) is
// loaded after the model is ready and opened when a continued segment first needs it. Requests are
// handled one at a time; a newer request supersedes the one in flight, which notices between steps
// and stops.
import * as ort from "onnxruntime-web/wasm";
import ortWasmUrl from "onnxruntime-web/ort-wasm-simd-threaded.wasm?url";
import ortMjsUrl from "onnxruntime-web/ort-wasm-simd-threaded.mjs?url";
import { appFiles, parseManifest, ManifestError, GRAPH_KEYS, isGraphKey, type FileEntry, type FileKey, type GraphKey, type Manifest } from "./manifest";
import { loadFile, LoadError, pruneCache } from "./loader";
import { PromptTokenizer } from "./text";
import { MotionGenerator } from "./pipeline";
import type { FromWorker, GenerateRequest, Motion, TimelineRequest, ToWorker } from "./protocol";
import { runTimeline } from "./timeline-run";
import { fp32Weights, openGraph, type WeightsBlock } from "./prepared";
import type { RebuildReply, RebuildRequest } from "./rebuild-worker";

interface Model {
  manifest: Manifest;
  generator: MotionGenerator;
}

const post = (m: FromWorker, transfer: Transferable[] = []): void => (self as unknown as Worker).postMessage(m, transfer);

let model: Model | null = null;
let latest = -1; // id of the newest request
let pending: GenerateRequest | TimelineRequest | null = null;
let running = false;

// ORT creates its WebAssembly.Memory in JS and passes it as an import; remember it so that each
// result can report the WASM heap size (it only grows; docs/bench.md).
const wasmMemories: WebAssembly.Memory[] = [];
for (const name of ["instantiate", "instantiateStreaming"] as const) {
  const original = (WebAssembly[name] as (m: unknown, imports?: WebAssembly.Imports) => Promise<unknown>).bind(WebAssembly);
  (WebAssembly as Record<string, unknown>)[name] = (m: unknown, imports?: WebAssembly.Imports) => {
    for (const mod of Object.values(imports ?? {})) for (const v of Object.values(mod)) if (v instanceof WebAssembly.Memory) wasmMemories.push(v);
    return original(m, imports);
  };
}
const wasmBytes = (): number => wasmMemories.reduce((s, m) => s + m.buffer.byteLength, 0);

// A prepared graph's fp32 weights, rebuilt on a worker of their own (src/rebuild-worker.ts), or here
// where a worker cannot start one.
let rebuilder: Worker | null | undefined;
let rebuildId = 0;
const rebuilding = new Map<number, { resolve: (w: Float32Array) => void; reject: (e: Error) => void }>();
function rebuild(weights: ArrayBuffer, blocks: WeightsBlock[]): Promise<Float32Array> {
  if (rebuilder === undefined) {
    try {
      rebuilder = new Worker(new URL("./rebuild-worker.ts", import.meta.url), { type: "module" });
      rebuilder.onmessage = (e: MessageEvent<RebuildReply>) => {
        const r = rebuilding.get(e.data.id)!;
        rebuilding.delete(e.data.id);
        if ("fp32" in e.data) r.resolve(e.data.fp32);
        else r.reject(new Error(e.data.error));
      };
    } catch {
      rebuilder = null;
    }
  }
  if (!rebuilder) return Promise.resolve().then(() => fp32Weights(new Uint8Array(weights), blocks));
  const id = rebuildId++;
  return new Promise((resolve, reject) => {
    rebuilding.set(id, { resolve, reject });
    rebuilder!.postMessage({ id, weights, blocks } satisfies RebuildRequest, [weights]);
  });
}

async function init(modelsUrl: string, threads: number): Promise<void> {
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
    throw new LoadError(`models/manifest.json could not be loaded (HTTP ${res.status})`, "No model is exported yet: run `attt2m export --vq RUN --gpt RUN` (docs/export.md) so public/models/ holds manifest.json and the model files, then rebuild with npm run demo.");
  }
  let manifest: Manifest;
  try {
    manifest = parseManifest(await res.json());
  } catch (e) {
    if (e instanceof ManifestError) throw new LoadError(e.message, "The manifest does not match what this app reads (docs/contract.md): re-run the ONNX export.");
    throw new LoadError(`models/manifest.json is not valid JSON: ${(e as Error).message}`, "Re-run the ONNX export.");
  }
  post({ type: "manifest", manifest });
  const all = appFiles(manifest); // residual_step.onnx only with a residual generator
  const keys = all.filter((k) => k !== "generator_prefill"); // what "ready" waits for
  const weightsOf = (k: FileKey) => (isGraphKey(k) ? manifest.files[k]?.weights : undefined); // a prepared graph's weights file
  const total = keys.reduce((s, k) => s + manifest.files[k]!.bytes + (weightsOf(k)?.bytes ?? 0), 0);
  const loaded: Record<string, number> = {};
  let allCached = true;
  const data: Partial<Record<FileKey, ArrayBuffer>> = {}; // each file's bytes until its session or the tokenizer has read them
  const fp32: Partial<Record<GraphKey, Promise<Float32Array>>> = {}; // a prepared graph's rebuilt weights, until its session is open
  ort.env.wasm.wasmPaths = { mjs: ortMjsUrl, wasm: ortWasmUrl };
  // default 1 (the page's ?threads=N overrides): measured, threads do not help step-by-step decoding on small CPUs (docs/bench.md)
  ort.env.wasm.numThreads = threads;
  const open = async (k: GraphKey): Promise<ort.InferenceSession> => {
    try {
      const w = manifest.files[k]!.weights;
      return await openGraph(ort, new Uint8Array(data[k]!), w && { entry: w, fp32: await fp32[k]! });
    } catch (e) {
      throw new LoadError(`onnxruntime could not open ${manifest.files[k]!.path}: ${(e as Error).message ?? e}`, "WebAssembly may be blocked, or the file is not a valid ONNX model: re-run the export and reload.");
    }
  };
  // Each graph's session is created as soon as its file is verified, while the larger files are
  // still downloading (the first one also starts ORT's WebAssembly). One at a time: ORT's WASM
  // runs on this thread. Measured: docs/bench.md, "What the app does for speed".
  const sessions: Partial<Record<GraphKey, Promise<ort.InferenceSession>>> = {};
  let queue: Promise<unknown> = Promise.resolve();
  const abort = new AbortController(); // the first failure stops the other downloads
  await Promise.all(
    keys.map(async (k) => {
      const progress = (key: string) => (n: number) => {
        loaded[key] = n;
        post({ type: "progress", loaded: Object.values(loaded).reduce((a, b) => a + b, 0), total });
      };
      const w = weightsOf(k);
      const [r, rw] = await Promise.all([loadFile(base, manifest.files[k]!, abort.signal, progress(k)), w && loadFile(base, w, abort.signal, progress(`${k}.weights`))]);
      data[k] = r.data;
      if (rw) fp32[k as GraphKey] = rebuild(rw.data, w!.blocks);
      allCached &&= r.fromCache && (rw?.fromCache ?? true);
      if (isGraphKey(k)) {
        const s = queue.then(() => open(k));
        s.catch(() => undefined); // handled below, after the downloads
        queue = s.catch(() => undefined);
        sessions[k] = s;
      }
    }),
  ).catch((e: unknown) => {
    abort.abort();
    throw e;
  });
  void pruneCache(base, all.flatMap((k) => [manifest.files[k]!, ...(weightsOf(k) ? [weightsOf(k)!] : [])]));
  const filesMs = performance.now() - t0;
  const dec = new TextDecoder();
  let tokenizer: PromptTokenizer;
  try {
    tokenizer = new PromptTokenizer(JSON.parse(dec.decode(data.tokenizer!)), JSON.parse(dec.decode(data.tokenizer_config!)), manifest.text);
  } catch (e) {
    throw new LoadError(`the tokenizer files could not be read: ${(e as Error).message}`, "Re-run the ONNX export.");
  }
  const [textEncoder, wordKv, generatorStep, vqDecoder, residualStep] = await Promise.all(GRAPH_KEYS.map((k) => sessions[k] ?? Promise.resolve(undefined)));
  for (const k of keys) {
    delete data[k]; // the sessions hold their own copies
    if (isGraphKey(k)) delete fp32[k];
  }
  // The prefill graph is downloaded, checked and cached after "ready" (so a return visit has it);
  // its session, which holds the step's weights a second time, is opened when a timeline first
  // continues a segment. A failure is reported by that segment.
  const pf = manifest.files.generator_prefill;
  const later = (f: FileEntry) => new Promise<void>((resolve) => setTimeout(resolve, 0)).then(() => loadFile(base, f, new AbortController().signal, () => undefined));
  const prefillFile = pf ? Promise.all([later(pf), pf.weights ? later(pf.weights) : undefined]) : undefined;
  prefillFile?.catch(() => undefined);
  let prefillSession: Promise<ort.InferenceSession> | undefined;
  const opened = {
    textEncoder: textEncoder!, wordKv: wordKv!, generatorStep: generatorStep!, vqDecoder: vqDecoder!, residualStep,
    get generatorPrefill() {
      return prefillFile && (prefillSession ??= prefillFile.then(([r, rw]) => {
        data.generator_prefill = r.data;
        if (rw) fp32.generator_prefill = rebuild(rw.data, pf!.weights!.blocks);
        return open("generator_prefill").finally(() => {
          delete data.generator_prefill;
          delete fp32.generator_prefill;
        });
      }));
    },
  };
  model = { manifest, generator: new MotionGenerator(ort, manifest, tokenizer, opened) };
  post({ type: "ready", manifest, fromCache: allCached, loadMs: performance.now() - t0, filesMs });
}

/** One motion nobody asked for, run once after "ready": a fresh page runs ORT's WebAssembly in V8's
 * baseline code until the functions a generation uses are hot and optimised, so without it the first
 * motion a person asks for takes about twice as long as the next ones (docs/bench.md); Chrome also
 * caches the optimised code for the next visit only once enough of it exists. A request that
 * arrives meanwhile stops it at its next step. */
const WARM_UP_PROMPT = "a person walks forward and waves";
async function warmUp(): Promise<void> {
  if (!model || running || pending) return;
  running = true;
  const id = latest;
  try {
    await model.generator.generateMany([WARM_UP_PROMPT], 0, null, { shouldStop: () => latest !== id });
  } catch {
    // nothing was asked for: a failure here costs only its time, and the request that meets it reports it
  }
  running = false;
  void pump();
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
      if (req.type === "timeline") {
        await timeline(model, req, t0);
        continue;
      }
      // the compare view's prompts as batches (src/pipeline.ts generateMany)
      const motions: Motion[] =
        (await model.generator.generateMany(req.prompts, req.seeds ?? req.seed, req.codes, {
          shouldStop: () => latest !== req.id,
          onStep: (step, prompt) => post({ type: "step", id: req.id, prompt, step }),
        }, req.guidance, req.temperature)) ?? [];
      if (motions.length < req.prompts.length || latest !== req.id) post({ type: "superseded", id: req.id });
      else post({ type: "result", id: req.id, motions, ms: performance.now() - t0, wasmBytes: wasmBytes() }, motions.flatMap((mo) => [mo.joints.buffer, mo.attention.buffer]));
    } catch (e) {
      post({ type: "error", id: req.id, message: (e as Error).message ?? String(e), hint: "" });
    }
  }
  running = false;
}

/** A timeline of prompts (src/timeline-run.ts): one "segment" message per segment as it is ready,
 * with the whole motion so far, so that the page plays the first while the next is sampled. */
async function timeline(m: Model, req: TimelineRequest, t0: number): Promise<void> {
  const done = await runTimeline(m.generator, req.segments, req.seed, {
    shouldStop: () => latest !== req.id,
    onStep: (step, segment) => post({ type: "step", id: req.id, prompt: segment, step }),
    onSegment: (segment, motion) => {
      const joints = motion.joints;
      post({ type: "segment", id: req.id, count: req.segments.length, segment, guidance: req.guidance ?? m.manifest.sampling.guidance, temperature: req.temperature ?? m.manifest.sampling.temperature, frames: motion.frames, joints, ms: performance.now() - t0, wasmBytes: wasmBytes() }, [joints.buffer, segment.attention.buffer]);
    },
  }, req.guidance, req.temperature);
  if (done === null) post({ type: "superseded", id: req.id });
}

self.onmessage = (ev: MessageEvent<ToWorker>): void => {
  const msg = ev.data;
  if (msg.type === "init") {
    init(msg.modelsUrl, msg.threads).then(warmUp, (e: unknown) => {
      const err = e instanceof LoadError ? e : new LoadError(String((e as Error).message ?? e), "Reload the page; if it persists, re-run the ONNX export.");
      post({ type: "error", id: null, message: err.message, hint: err.hint });
    });
  } else if (msg.type === "generate" || msg.type === "timeline") {
    latest = msg.id;
    pending = msg;
    void pump();
  }
};
