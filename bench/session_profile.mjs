// Session creation time of each graph in onnxruntime-web (WASM, Node, 1 thread) per graph
// optimisation level, and the first text-encoder run. node bench/session_profile.mjs [models dir]
import * as ort from "onnxruntime-web";
import { readFileSync } from "node:fs";
import path from "node:path";

const dir = process.argv[2] ?? "public/models";
const mf = JSON.parse(readFileSync(path.join(dir, "manifest.json"), "utf8"));
if (Object.values(mf.files).some((e) => e.weights)) {
  console.error(`${dir}: prepared graphs open with the optimiser off, at no other level (docs/export.md "Prepared graphs"); time them with bench/session_cold.mjs, or give an export without --prepare`);
  process.exit(2);
}
ort.env.wasm.numThreads = 1;
ort.env.logLevel = "error";
const bytes = Object.fromEntries(["text_encoder", "word_kv", "generator_step", "vq_decoder"].map((k) => [k, new Uint8Array(readFileSync(path.join(dir, mf.files[k].path)))]));
await ort.InferenceSession.create(bytes.vq_decoder); // compile the .wasm once
for (const level of (process.argv.slice(3).length ? process.argv.slice(3) : ["all", "extended", "basic"])) {
  const row = { level };
  for (const [k, b] of Object.entries(bytes)) {
    const t0 = performance.now();
    const s = await ort.InferenceSession.create(b, { executionProviders: ["wasm"], graphOptimizationLevel: level });
    row[`${k}_create_ms`] = +(performance.now() - t0).toFixed(1);
    if (k === "text_encoder") {
      const L = 12;
      const feeds = { input_ids: new ort.Tensor("int64", BigInt64Array.from({ length: L }, (_, i) => BigInt(i === 0 ? 101 : i === L - 1 ? 102 : 2000 + i)), [1, L]), attention_mask: new ort.Tensor("int64", new BigInt64Array(L).fill(1n), [1, L]) };
      await s.run(feeds);
      const t1 = performance.now();
      for (let r = 0; r < 5; r++) await s.run(feeds);
      row.text_encoder_run_ms = +((performance.now() - t1) / 5).toFixed(1);
    }
    await s.release();
  }
  console.log(JSON.stringify(row));
}
