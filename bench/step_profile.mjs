// Where the time of one 49-code step loop goes in onnxruntime-web (WASM, Node, 1 thread):
// session.run versus the JS around it, for prompts of N word pieces (word_kv.onnx once, then 50
// steps of generator_step.onnx, as web/src/pipeline.ts does). node bench/step_profile.mjs [models dir] [N ...]
import * as ort from "onnxruntime-web";
import { graphs } from "./graphs.mjs";

const dir = process.argv[2] ?? "public/models";
ort.env.wasm.numThreads = 1;
const { manifest: mf, open } = await graphs(ort, dir); // as the app opens them (prepared or not)
const g = mf.generator;
const s = await open("generator_step");
const kv = await open("word_kv");
const E = 384, [nG, H, Dh] = [g.n_layer_global, g.n_head, g.head_dim];
const sentence = new ort.Tensor("float32", new Float32Array(E).fill(0.05), [1, E]);
let words, wordMask;
async function loop() {
  let pk = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
  let pv = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
  let inRun = 0;
  const t0 = performance.now();
  const { word_key, word_value } = await kv.run({ words });
  for (let i = 0; i <= 49; i++) {
    const feeds = { code: new ort.Tensor("int64", BigInt64Array.of(BigInt(i % 7)), [1, 1]), position: new ort.Tensor("int64", BigInt64Array.of(BigInt(i)), [1]), sentence, word_key, word_value, word_mask: wordMask, past_key: pk, past_value: pv };
    const a = performance.now();
    const out = await s.run(feeds);
    inRun += performance.now() - a;
    pk.dispose(); pv.dispose();
    pk = out.present_key; pv = out.present_value;
    out.cross_attention.data.slice();
  }
  return [performance.now() - t0, inRun];
}
for (const N of (process.argv.length > 3 ? process.argv.slice(3) : ["8"]).map(Number)) {
  words = new ort.Tensor("float32", new Float32Array(N * E).fill(0.02), [1, N, E]);
  wordMask = new ort.Tensor("float32", new Float32Array(N).fill(1), [1, N]);
  for (let k = 0; k < 2; k++) await loop();
  const r = [];
  for (let k = 0; k < 10; k++) r.push(await loop());
  r.sort((a, b) => a[0] - b[0]);
  const [tot, run] = r[5];
  // min: the least disturbed loop on a shared machine; median: the typical one
  console.log(JSON.stringify({ word_pieces: N, steps: 50, loop_ms_min: +r[0][0].toFixed(1), loop_ms_median: +tot.toFixed(1), in_session_run_ms_median: +run.toFixed(1), outside_ms_median: +(tot - run).toFixed(1) }));
}
