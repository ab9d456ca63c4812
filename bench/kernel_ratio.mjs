// Node side of bench/kernel_ratio.py: times each graph of SPECS.json in onnxruntime-web (WASM,
// 1 thread), with the same inputs the Python side builds. Prints {name: [ms, ...]} as JSON.
//   node bench/kernel_ratio.mjs SPECS.json REPS
import * as ort from "onnxruntime-web";
import { readFileSync } from "node:fs";

const [specFile, repsArg] = process.argv.slice(2);
const specs = JSON.parse(readFileSync(specFile, "utf8"));
const reps = Number(repsArg ?? 30);
ort.env.wasm.numThreads = 1;

function tensor(s) {
  const n = s.shape.reduce((a, b) => a * b, 1);
  if (s.dtype === "int64") return new ort.Tensor("int64", new BigInt64Array(n).fill(BigInt(s.fill ?? 0)), s.shape);
  const a = new Float32Array(n);
  for (let i = 0; i < n; i++) a[i] = s.fill ?? ((i % 17) - 8) * 0.01; // the ramp of kernel_ratio.py's feed()
  return new ort.Tensor("float32", a, s.shape);
}

const out = {};
for (const spec of specs) {
  const sess = await ort.InferenceSession.create(new Uint8Array(readFileSync(spec.file)), { executionProviders: ["wasm"], graphOptimizationLevel: "all" });
  const feeds = Object.fromEntries(Object.entries(spec.inputs).map(([k, s]) => [k, tensor(s)]));
  for (let i = 0; i < 5; i++) await sess.run(feeds);
  const ts = [];
  for (let i = 0; i < reps; i++) {
    const t0 = performance.now();
    await sess.run(feeds);
    ts.push(performance.now() - t0);
  }
  out[spec.name] = ts;
  await sess.release();
}
console.log(JSON.stringify(out));
