// A model folder's graphs opened in onnxruntime-web in Node as the app opens them
// (web/src/prepared.ts `openGraph`, compiled here once: a prepared graph with its weights rebuilt,
// optimiser off; any other as exported, every optimisation).
//   const { open } = await graphs(ort, dir); const s = await open("generator_step");
import { execFileSync } from "node:child_process";
import { mkdtempSync, readFileSync } from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath, pathToFileURL } from "node:url";

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..");

/** web/src/prepared.ts as a module ({fp32Weights, openGraph}). */
export async function preparedModule() {
  const out = mkdtempSync(path.join(os.tmpdir(), "attt2m-prepared-"));
  execFileSync(path.join(root, "node_modules/.bin/tsc"), [path.join(root, "web/src/prepared.ts"), "--outDir", out, "--target", "es2022", "--module", "es2022", "--moduleResolution", "bundler", "--skipLibCheck", "--noCheck"], { stdio: "inherit" });
  return import(pathToFileURL(path.join(out, "prepared.js")).href);
}

export async function graphs(ort, dir) {
  const { fp32Weights, openGraph } = await preparedModule();
  const manifest = JSON.parse(readFileSync(path.join(dir, "manifest.json"), "utf8"));
  const read = (k) => {
    const e = manifest.files[k];
    return { graph: new Uint8Array(readFileSync(path.join(dir, e.path))), weights: e.weights && new Uint8Array(readFileSync(path.join(dir, e.weights.path))) };
  };
  /** key's session, as the app opens it. */
  const open = (k) => {
    const e = manifest.files[k];
    const { graph, weights } = read(k);
    return openGraph(ort, graph, e.weights && { entry: e.weights, fp32: fp32Weights(weights, e.weights.blocks) });
  };
  return { manifest, read, open, fp32Weights, openGraph };
}
