// Session creation of a model folder's five graphs in onnxruntime-web (WASM, Node, 1 thread) in a
// fresh process, in the worker's order (word_kv first: it also starts ORT's WebAssembly), as a first
// visit meets it: an exported graph at level "all", a prepared one (docs/export.md "Prepared graphs")
// at "disabled" with its weights rebuilt by web/src/prepared.ts (timed apart: the app rebuilds them
// on a worker of their own). One JSON row per run; interleave runs of two folders to compare:
//   for r in 1 2 3; do for d in A/models B/models; do node bench/session_cold.mjs $d; done; done
import path from "node:path";
import * as ort from "onnxruntime-web";
import { graphs } from "./graphs.mjs";

const dir = path.resolve(process.argv[2] ?? "public/models");
const { manifest, read, fp32Weights, openGraph } = await graphs(ort, dir);
ort.env.wasm.numThreads = 1;
ort.env.logLevel = "error";
const names = ["word_kv", "residual_step", "text_encoder", "generator_step", "vq_decoder"].filter((k) => manifest.files[k]);
const files = Object.fromEntries(names.map((k) => [k, read(k)]));
const row = { dir: process.argv[2] ?? "public/models", prepared: names.every((k) => manifest.files[k].weights) };
let sessions = 0, rebuild = 0;
for (const k of names) {
  const w = manifest.files[k].weights;
  const t0 = performance.now();
  const fp32 = w && fp32Weights(files[k].weights, w.blocks);
  const t1 = performance.now();
  await openGraph(ort, files[k].graph, w && { entry: w, fp32 });
  row[k] = +(performance.now() - t1).toFixed(0);
  sessions += performance.now() - t1;
  rebuild += t1 - t0;
}
console.log(JSON.stringify({ ...row, sessions_ms: +sessions.toFixed(0), rebuild_ms: +rebuild.toFixed(0) }));
