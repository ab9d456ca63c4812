// The T-position generator step of research/speculative.py (--cost writes it) in onnxruntime-web
// (WASM, 1 thread, Node), against the shipped one-position step: median ms a run at a cache of 20
// positions, rounds interleaved. node research/speculative_positions.mjs [GRAPH] [models dir]
import * as ort from "onnxruntime-web";
import { readFileSync } from "node:fs";
import { graphs } from "../bench/graphs.mjs";

const graph = process.argv[2] ?? "/tmp/attt2m_generator_steps.onnx";
const dir = process.argv[3] ?? "public/models";
ort.env.wasm.numThreads = 1;
const { manifest: mf, open } = await graphs(ort, dir); // the shipped graphs as the app opens them (prepared or not)
const g = mf.generator;
const one = await open("generator_step");
const multi = await ort.InferenceSession.create(new Uint8Array(readFileSync(graph)), { executionProviders: ["wasm"], graphOptimizationLevel: "all" });
const kv = await open("word_kv");
const E = 384, N = 10, P = 20, [nG, H, Dh] = [g.n_layer_global, g.n_head, g.head_dim];
const { word_key, word_value } = await kv.run({ words: new ort.Tensor("float32", new Float32Array(N * E).fill(0.02), [1, N, E]) });
const cache = new ort.Tensor("float32", new Float32Array(nG * H * P * Dh).fill(0.01), [nG, 1, H, P, Dh]);
const base = { position: new ort.Tensor("int64", BigInt64Array.of(BigInt(P)), [1]), sentence: new ort.Tensor("float32", new Float32Array(E).fill(0.05), [1, E]), word_key, word_value, word_mask: new ort.Tensor("float32", new Float32Array(N).fill(1), [1, N]), past_key: cache, past_value: cache };
async function median(s, T, reps = 100) {
  const feeds = { ...base, code: new ort.Tensor("int64", new BigInt64Array(T).fill(5n), [1, T]) };
  for (let k = 0; k < 10; k++) await s.run(feeds);
  const t = [];
  for (let k = 0; k < reps; k++) {
    const a = performance.now();
    await s.run(feeds);
    t.push(performance.now() - a);
  }
  return t.sort((a, b) => a - b)[reps >> 1];
}
const Ts = [1, 2, 4, 8, 12, 16];
const r = { one: [], ...Object.fromEntries(Ts.map((T) => [T, []])) };
for (let round = 0; round < 3; round++) {
  r.one.push(await median(one, 1));
  for (const T of Ts) r[T].push(await median(multi, T));
}
const mid = (xs) => [...xs].sort((a, b) => a - b)[xs.length >> 1];
console.log(`onnxruntime-web ${ort.env.versions.web}, WASM, 1 thread: median ms a run at a cache of ${P} (x the shipped one-position step), median of 3 rounds`);
console.log(`  shipped step, T = 1: ${mid(r.one).toFixed(3)}`);
for (const T of Ts) console.log(`  T = ${String(T).padStart(2)}: ${mid(r[T]).toFixed(3)} (${(mid(r[T]) / mid(r.one)).toFixed(2)}x)`);
