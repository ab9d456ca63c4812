// The whole browser pipeline (tokenizer, the three graphs in onnxruntime-web's WASM build,
// sampler, recovery) run in Node on the shipped model, against golden.json written by Python; and
// the same on fixtures/guided (make_guided_fixture.sh: a random tiny generator exported with
// classifier-free guidance 1.5, so the two-row path is checked whatever the shipped model samples
// with; its text encoder and tokenizer are the shipped files, checked by sha256).
import { describe, expect, it } from "vitest";
import { createHash } from "node:crypto";
import { existsSync, readFileSync } from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";
import * as ort from "onnxruntime-web";
import { parseManifest } from "../src/manifest";
import { PromptTokenizer } from "../src/text";
import { MotionGenerator } from "../src/pipeline";

// ATTT2M_PUBLIC_DIR: a folder holding models/ (a scratch export), as for vite
const models = process.env.ATTT2M_PUBLIC_DIR ? pathToFileURL(path.join(process.env.ATTT2M_PUBLIC_DIR, "models/")) : new URL("../../public/models/", import.meta.url);
const guided = new URL("./fixtures/guided/", import.meta.url);
const present = (dir: URL) => existsSync(new URL("manifest.json", dir)) && existsSync(new URL("golden.json", dir));

for (const [label, dir] of [["public/models", models], ["fixtures/guided (guidance 1.5)", guided]] as const)
describe.skipIf(!present(dir) || !present(models))(`MotionGenerator on ${label} (skipped: no exported model)`, () => {
  const setup = async () => {
    const manifest = parseManifest(JSON.parse(readFileSync(new URL("manifest.json", dir), "utf8")));
    // a file the folder lacks comes from public/models, and must be the one its manifest names
    const file = (k: Exclude<keyof typeof manifest.files, "golden">) => {
      const own = new URL(manifest.files[k].path, dir);
      if (existsSync(own)) return readFileSync(own);
      const b = readFileSync(new URL(manifest.files[k].path, models));
      expect(createHash("sha256").update(b).digest("hex"), `${label}: public/models/${manifest.files[k].path} is not the file its manifest names (rerun web/test/make_guided_fixture.sh)`).toBe(manifest.files[k].sha256);
      return b;
    };
    const tok = new PromptTokenizer(JSON.parse(file("tokenizer").toString()), JSON.parse(file("tokenizer_config").toString()), manifest.text);
    ort.env.wasm.numThreads = 1;
    const open = (k: "text_encoder" | "word_kv" | "generator_step" | "vq_decoder") => ort.InferenceSession.create(new Uint8Array(file(k)), { executionProviders: ["wasm"] });
    const sessions = { textEncoder: await open("text_encoder"), wordKv: await open("word_kv"), generatorStep: await open("generator_step"), vqDecoder: await open("vq_decoder") };
    return { manifest, gen: new MotionGenerator(ort, manifest, tok, sessions) };
  };

  it("reproduces golden.json's tokens and joints for every case, bit for bit in tokens", async () => {
    const { manifest, gen } = await setup();
    const golden = JSON.parse(readFileSync(new URL("golden.json", dir), "utf8"));
    const J = manifest.skeleton.n_joints;
    for (const c of golden.cases) {
      const m = (await gen.generate(c.text, c.seed, null, {}, c.guidance))!;
      expect(m.tokens, `${c.text} (seed ${c.seed})`).toEqual(c.tokens);
      expect(m.frames).toBe(c.frames);
      c.joints_sample.frames.forEach((f: number, k: number) => {
        const want: number[] = c.joints_sample.values[k].flat();
        const got = Array.from(m.joints.subarray(f * J * 3, (f + 1) * J * 3));
        const d = Math.max(...got.map((v, i) => Math.abs(v - want[i])));
        expect(d, `${c.text}: joints of frame ${f}`).toBeLessThan(1e-3);
      });
      // attention: one row per token, each a distribution over the word pieces
      const { n_layer_local: nL, n_head: H } = manifest.generator;
      const N = m.pieces.length;
      expect(m.attention.length).toBe(nL * H * m.tokens.length * N);
      for (let r = 0; r < nL * H * m.tokens.length; r++) {
        const s = m.attention.subarray(r * N, (r + 1) * N).reduce((a, b) => a + b, 0);
        expect(s).toBeCloseTo(1, 4);
      }
    }
  }, 120_000);

  it("a fixed length gives exactly that many codes; a superseded run returns null", async () => {
    const { gen } = await setup();
    const m = (await gen.generate("a person jumps", 5, 7))!;
    expect(m.tokens.length).toBe(7);
    expect(m.frames).toBe(28);
    let steps = 0;
    const r = await gen.generate("a person jumps", 5, null, { onStep: () => steps++, shouldStop: () => steps >= 2 });
    expect(r).toBeNull();
  }, 60_000);

  it("the compare view's batch equals each prompt run alone, bit for bit", async () => {
    const { gen } = await setup();
    // the first two have the same number of word pieces (one batch), the third its own
    const prompts = ["a person waves with the left hand", "a person waves with the right hand", "a person jumps"];
    for (const codes of [null, 6]) {
      const many = (await gen.generateMany(prompts, 3, codes))!;
      expect(many.map((m) => m.text)).toEqual(prompts);
      expect(many[0].pieces.length).toBe(many[1].pieces.length);
      for (const [k, p] of prompts.entries()) {
        const one = (await gen.generate(p, 3, codes))!;
        expect(many[k].tokens, p).toEqual(one.tokens);
        expect(Array.from(many[k].attention), `${p}: attention`).toEqual(Array.from(one.attention));
        expect(Array.from(many[k].joints), `${p}: joints`).toEqual(Array.from(one.joints));
      }
    }
    let steps = 0;
    expect(await gen.generateMany(prompts, 3, null, { onStep: () => steps++, shouldStop: () => steps >= 3 })).toBeNull();
  }, 120_000);

  it("the samples view's batch (one prompt, seeds s..s+3) equals each seed run alone, bit for bit", async () => {
    const { gen } = await setup();
    const p = "a person walks forward and waves with the left hand";
    const seeds = [7, 8, 9, 10];
    const many = (await gen.generateMany(seeds.map(() => p), seeds, null))!;
    expect(many.map((m) => m.seed)).toEqual(seeds);
    for (const [k, s] of seeds.entries()) {
      const one = (await gen.generate(p, s, null))!;
      expect(many[k].tokens, `seed ${s}`).toEqual(one.tokens);
      expect(Array.from(many[k].joints), `seed ${s}: joints`).toEqual(Array.from(one.joints));
    }
    expect(new Set(many.map((m) => m.tokens.join())).size, "four seeds gave four motions").toBeGreaterThan(1);
    await expect(gen.generateMany([p, p], [1], null)).rejects.toThrow("1 seeds for 2 prompts");
  }, 120_000);
});

// golden.json's cases are all at the manifest's temperature: fixtures/variety.json
// (make_variety_fixture.py) holds Python's tokens for the shipped model at other temperatures
const variety = JSON.parse(readFileSync(new URL("./fixtures/variety.json", import.meta.url), "utf8"));
describe.skipIf(!present(models) || !!process.env.ATTT2M_PUBLIC_DIR)("MotionGenerator on public/models at other temperatures (the app's variety)", () => {
  it("gives Python's tokens at every temperature of fixtures/variety.json, bit for bit", async () => {
    const manifest = parseManifest(JSON.parse(readFileSync(new URL("manifest.json", models), "utf8")));
    expect(manifest.files.generator_step.sha256, `fixtures/variety.json was made with ${variety.model.model_version}, public/models holds ${manifest.model_version}: rerun .venv/bin/python web/test/make_variety_fixture.py`).toBe(variety.model.generator_step_sha256);
    const file = (k: Exclude<keyof typeof manifest.files, "golden">) => readFileSync(new URL(manifest.files[k].path, models));
    const tok = new PromptTokenizer(JSON.parse(file("tokenizer").toString()), JSON.parse(file("tokenizer_config").toString()), manifest.text);
    ort.env.wasm.numThreads = 1;
    const open = (k: "text_encoder" | "word_kv" | "generator_step" | "vq_decoder") => ort.InferenceSession.create(new Uint8Array(file(k)), { executionProviders: ["wasm"] });
    const gen = new MotionGenerator(ort, manifest, tok, { textEncoder: await open("text_encoder"), wordKv: await open("word_kv"), generatorStep: await open("generator_step"), vqDecoder: await open("vq_decoder") });
    const cases = variety.model.cases as { text: string; seed: number; temperature: number; tokens: number[] }[];
    expect(cases.every((c) => c.temperature !== manifest.sampling.temperature)).toBe(true);
    let differs = 0; // cases whose tokens are not those of the manifest's temperature
    for (const c of cases) {
      const m = (await gen.generate(c.text, c.seed, null, {}, null, c.temperature))!;
      expect(m.tokens, `${c.text} (seed ${c.seed}, temperature ${c.temperature})`).toEqual(c.tokens);
      expect(m.temperature).toBe(c.temperature);
      if ((await gen.generate(c.text, c.seed, null))!.tokens.join() !== c.tokens.join()) differs++;
    }
    expect(differs, "the temperature changes the tokens").toBeGreaterThan(cases.length / 2);
    // the samples view's batch at a temperature: each seed as alone
    const c = cases[1];
    const many = (await gen.generateMany([c.text, c.text], [c.seed, c.seed + 1], null, {}, null, c.temperature))!;
    expect(many[0].tokens).toEqual(c.tokens);
    expect(many[1].tokens).toEqual((await gen.generate(c.text, c.seed + 1, null, {}, null, c.temperature))!.tokens);
    // null = the manifest's temperature; a temperature <= 0 is refused with a message that names it
    expect((await gen.generate(c.text, c.seed, null))!.temperature).toBe(manifest.sampling.temperature);
    await expect(gen.generate(c.text, c.seed, null, {}, null, 0)).rejects.toThrow(/variety \(sampling temperature\) must be a number > 0/);
  }, 120_000);
});
