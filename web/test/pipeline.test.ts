// The whole browser pipeline (tokenizer, the three graphs in onnxruntime-web's WASM build,
// sampler, recovery) run in Node on the shipped model, against golden.json written by Python; and
// the same on fixtures/guided (make_guided_fixture.sh: a random tiny generator exported with
// classifier-free guidance 1.5, so the two-row path is checked whatever the shipped model samples
// with; its text encoder and tokenizer are the shipped files, checked by sha256); and on
// fixtures/residual (make_residual_fixture.py: a random tiny model with a residual generator, its
// residual passes guided at 1.5), whose golden.json also holds each case's residual codes.
import { describe, expect, it } from "vitest";
import { createHash } from "node:crypto";
import { existsSync, readFileSync } from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";
import * as ort from "onnxruntime-web";
import { parseManifest, type GraphEntry, type Manifest } from "../src/manifest";
import { fp32Weights, openGraph } from "../src/prepared";
import { PromptTokenizer } from "../src/text";
import { MotionGenerator } from "../src/pipeline";

// ATTT2M_PUBLIC_DIR: a folder holding models/ (a scratch export), as for vite
const models = process.env.ATTT2M_PUBLIC_DIR ? pathToFileURL(path.join(process.env.ATTT2M_PUBLIC_DIR, "models/")) : new URL("../../public/models/", import.meta.url);
const guided = new URL("./fixtures/guided/", import.meta.url);
const residual = new URL("./fixtures/residual/", import.meta.url);
const present = (dir: URL) => existsSync(new URL("manifest.json", dir)) && existsSync(new URL("golden.json", dir));

/** A MotionGenerator on the model in `dir`: a file the folder lacks comes from public/models, and must be the one its manifest names. */
async function openModel(dir: URL, label: string, edit: (m: Manifest) => Manifest = (m) => m) {
  const manifest = edit(parseManifest(JSON.parse(readFileSync(new URL("manifest.json", dir), "utf8"))));
  const file = (k: Exclude<keyof typeof manifest.files, "golden">, weights = false) => {
    const entry = weights ? (manifest.files[k] as GraphEntry).weights! : manifest.files[k]!;
    const own = new URL(entry.path, dir);
    if (existsSync(own)) return readFileSync(own);
    const b = readFileSync(new URL(entry.path, models));
    expect(createHash("sha256").update(b).digest("hex"), `${label}: public/models/${entry.path} is not the file its manifest names (rerun its web/test/make_*_fixture script)`).toBe(entry.sha256);
    return b;
  };
  const tok = new PromptTokenizer(JSON.parse(file("tokenizer").toString()), JSON.parse(file("tokenizer_config").toString()), manifest.text);
  ort.env.wasm.numThreads = 1;
  const open = (k: "text_encoder" | "word_kv" | "generator_step" | "vq_decoder" | "residual_step") => {
    const w = manifest.files[k]!.weights;
    return openGraph(ort, new Uint8Array(file(k)), w && { entry: w, fp32: fp32Weights(new Uint8Array(file(k, true)), w.blocks) });
  };
  const sessions = {
    textEncoder: await open("text_encoder"), wordKv: await open("word_kv"), generatorStep: await open("generator_step"), vqDecoder: await open("vq_decoder"),
    residualStep: manifest.residual ? await open("residual_step") : undefined,
  };
  return { manifest, tok, sessions, gen: new MotionGenerator(ort, manifest, tok, sessions) };
}

for (const [label, dir] of [["public/models", models], ["fixtures/guided (guidance 1.5)", guided], ["fixtures/residual (2 residual layers)", residual]] as const)
describe.skipIf(!present(dir) || !present(models))(`MotionGenerator on ${label} (skipped: no exported model)`, () => {
  const setup = () => openModel(dir, label);

  it("reproduces golden.json's tokens and joints for every case, bit for bit in tokens", async () => {
    const { manifest, gen } = await setup();
    const golden = JSON.parse(readFileSync(new URL("golden.json", dir), "utf8"));
    const J = manifest.skeleton.n_joints;
    for (const c of golden.cases) {
      const m = (await gen.generate(c.text, c.seed, null, {}, c.guidance))!;
      expect(m.tokens, `${c.text} (seed ${c.seed})`).toEqual(c.tokens);
      // with a residual generator: every layer's codes, bit for bit (and the joints are decoded from them)
      expect(m.residualCodes, `${c.text} (seed ${c.seed}): residual codes`).toEqual(manifest.residual ? c.residual_codes : null);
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
      expect(many[k].residualCodes, `seed ${s}: residual codes`).toEqual(one.residualCodes);
      expect(Array.from(many[k].joints), `seed ${s}: joints`).toEqual(Array.from(one.joints));
    }
    expect(new Set(many.map((m) => m.tokens.join())).size, "four seeds gave four motions").toBeGreaterThan(1);
    await expect(gen.generateMany([p, p], [1], null)).rejects.toThrow("1 seeds for 2 prompts");
  }, 120_000);
});

// fixtures/residual/cases.json (make_residual_fixture.py): Python's residual codes at residual
// settings other than the manifest's, and the samples view's seeds, each computed alone
describe.skipIf(!present(residual) || !present(models))("the residual passes on fixtures/residual", () => {
  const want = JSON.parse(readFileSync(new URL("cases.json", residual), "utf8"));

  it("give Python's residual codes bit for bit at every residual setting (unguided, argmax, temperature, top_k)", async () => {
    const { manifest } = await openModel(residual, "fixtures/residual");
    expect(want.model_version).toBe(manifest.model_version);
    const cases = want.cases as { text: string; seed: number; tokens: number[]; residual: Record<string, number>; residual_codes: number[][] }[];
    const settings = [...new Set(cases.map((c) => JSON.stringify(c.residual)))];
    for (const setting of settings) {
      const r = JSON.parse(setting) as Record<string, number>;
      // the manifest's residual sampling with this case's settings (MotionGenerator reads the manifest's)
      const { gen } = await openModel(residual, "fixtures/residual", (m) => ({ ...m, residual: { ...m.residual!, sampling: { ...m.residual!.sampling, ...r } } }));
      for (const c of cases.filter((x) => JSON.stringify(x.residual) === setting)) {
        const m = (await gen.generate(c.text, c.seed, null))!;
        expect(m.tokens, `${c.text} (seed ${c.seed})`).toEqual(c.tokens);
        expect(m.residualCodes, `${c.text} (seed ${c.seed}, ${setting})`).toEqual(c.residual_codes);
      }
    }
    expect(settings.length).toBeGreaterThanOrEqual(4);
    // the settings matter: each prompt's residual codes differ between most of them
    for (const c of cases.filter((x) => x.residual === cases[0].residual)) {
      const distinct = new Set(cases.filter((x) => x.text === c.text).map((x) => JSON.stringify(x.residual_codes)));
      expect(distinct.size, c.text).toBeGreaterThan(settings.length / 2);
    }
  }, 120_000);

  it("the samples view's batch: each seed's own stream, Python's codes for that seed alone; the compare view's batch too", async () => {
    const { gen, manifest } = await openModel(residual, "fixtures/residual");
    const { text, motions } = want.samples as { text: string; motions: { seed: number; residual_codes: number[][] }[] };
    const seeds = motions.map((m) => m.seed);
    const many = (await gen.generateMany(seeds.map(() => text), seeds, null))!;
    many.forEach((m, k) => {
      expect(m.residualCodes, `seed ${seeds[k]}`).toEqual(motions[k].residual_codes);
      expect(m.residualCodes!.map((row) => row[0]), "column 0 is the base codes").toEqual(m.tokens);
      expect(m.residualCodes!.every((row) => row.length === 1 + manifest.residual!.layers && row.slice(1).every((c) => c >= 0 && c < manifest.residual!.codebook_size))).toBe(true);
    });
    expect(new Set(many.map((m) => JSON.stringify(m.residualCodes))).size, "four seeds, four streams").toBe(seeds.length);
    // the compare view's batch (one seed, two prompts of the same piece count) as each alone
    const prompts = ["a person waves with the left hand", "a person waves with the right hand"];
    const pair = (await gen.generateMany(prompts, 5, null))!;
    for (const [k, p] of prompts.entries()) expect(pair[k].residualCodes, p).toEqual((await gen.generate(p, 5, null))!.residualCodes);
  }, 120_000);

  it("a request superseded during the residual passes stops after the pass in flight", async () => {
    const { manifest, tok, sessions } = await openModel(residual, "fixtures/residual");
    let passes = 0;
    const residualStep = { run: (feeds: Record<string, ort.Tensor>) => (passes++, sessions.residualStep!.run(feeds)) } as unknown as ort.InferenceSession;
    const gen = new MotionGenerator(ort, manifest, tok, { ...sessions, residualStep });
    expect(await gen.generate("a person jumps", 1, null, { shouldStop: () => passes >= 1 })).toBeNull();
    expect(passes).toBe(1);
    passes = 0;
    expect((await gen.generate("a person jumps", 1, null))!.residualCodes).not.toBeNull();
    expect(passes).toBe(manifest.residual!.layers); // one run per layer, for the whole motion
  }, 60_000);
});

// golden.json's cases are all at the manifest's temperature: fixtures/variety.json
// (make_variety_fixture.py) holds Python's tokens for the shipped model at other temperatures
const variety = JSON.parse(readFileSync(new URL("./fixtures/variety.json", import.meta.url), "utf8"));
describe.skipIf(!present(models) || !!process.env.ATTT2M_PUBLIC_DIR)("MotionGenerator on public/models at other temperatures (the app's variety)", () => {
  it("gives Python's tokens at every temperature of fixtures/variety.json, bit for bit", async () => {
    const { manifest, gen } = await openModel(models, "public/models");
    expect(manifest.files.generator_step.sha256, `fixtures/variety.json was made with ${variety.model.model_version}, public/models holds ${manifest.model_version}: rerun .venv/bin/python web/test/make_variety_fixture.py`).toBe(variety.model.generator_step_sha256);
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
