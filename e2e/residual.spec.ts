// A model with a residual generator in the production build: the page's requests for the model's
// own files are answered with web/test/fixtures/residual (make_residual_fixture.py: a random tiny
// model with 2 residual layers, its passes guided); the text encoder and tokenizer are the shipped
// files its manifest names. The worker loads residual_step.onnx, runs the R passes after the base
// codes, and the decoder reads every layer: the tokens and the joints are golden.json's (Python's,
// decoded from all 1 + R layers), and the JSON download holds Python's residual codes.
import { test, expect } from "@playwright/test";
import { readFileSync } from "node:fs";
import { generate, openReady, watch } from "./helpers";

const fixture = new URL("../web/test/fixtures/residual/", import.meta.url);
const OWN = ["manifest.json", "golden.json", "word_kv.onnx", "generator_step.onnx", "vq_decoder.onnx", "residual_step.onnx"];

test("a residual generator's model: golden tokens and joints (every layer decoded), residual codes in the JSON", async ({ page }) => {
  const w = watch(page);
  const served: string[] = [];
  for (const name of OWN) {
    await page.route(`**/models/${name}`, (r) => {
      served.push(name);
      return r.fulfill({ status: 200, body: readFileSync(new URL(name, fixture)), headers: { "content-type": name.endsWith(".json") ? "application/json" : "application/octet-stream" } });
    });
  }
  await openReady(page);
  expect(served).toContain("residual_step.onnx");
  const manifest = (await page.evaluate(() => window.__attt2m.manifest)) as { model_version: string; residual: { layers: number } | null };
  expect(manifest.residual?.layers).toBe(2);
  const golden = JSON.parse(readFileSync(new URL("golden.json", fixture), "utf8")) as { cases: { text: string; seed: number; tokens: number[]; residual_codes: number[][]; frames: number; joints_sample: { frames: number[]; values: number[][][] } }[] };
  for (const c of golden.cases.slice(0, 3)) {
    const r = await generate(page, c.text, c.seed);
    expect(r.tokens, `tokens for "${c.text}" seed ${c.seed}`).toEqual(c.tokens);
    expect(r.joints.length).toBe(c.frames);
    c.joints_sample.frames.forEach((f, k) => {
      const want = c.joints_sample.values[k].flat();
      const d = Math.max(...r.joints[f].flat().map((v, i) => Math.abs(v - want[i])));
      expect(d, `"${c.text}": joints of frame ${f}`).toBeLessThan(2e-3);
    });
  }
  // the JSON download: attt2m generate's fields, residual_codes after tokens
  const last = golden.cases[2];
  const [download] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-json").click()]);
  const j = JSON.parse(readFileSync((await download.path())!, "utf8"));
  expect(Object.keys(j).slice(0, 5)).toEqual(["text", "seed", "fps", "tokens", "residual_codes"]);
  expect(j.residual_codes).toEqual(last.residual_codes);
  expect(w.errors).toEqual([]);
});
