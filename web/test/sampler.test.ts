import { describe, expect, it } from "vitest";
import { readFileSync } from "node:fs";
import { Mulberry32, residualRng, residualStep, sampleStep, sampleTokens } from "../src/sampler";

const py = JSON.parse(readFileSync(new URL("./fixtures/python.json", import.meta.url), "utf8"));

describe("Mulberry32", () => {
  it("draws the same uint32 sequence as Python for every seed (incl. negative and >= 2^32)", () => {
    for (const [seed, want] of Object.entries(py.draws as Record<string, number[]>)) {
      const r = new Mulberry32(BigInt(seed));
      expect(want.map(() => r.nextUint32()), `seed ${seed}`).toEqual(want);
    }
  });
  it("floats are out / 2^32 in [0, 1)", () => {
    const a = new Mulberry32(7);
    const b = new Mulberry32(7);
    for (let k = 0; k < 100; k++) {
      const u = a.next();
      expect(u).toBe(b.nextUint32() / 2 ** 32);
      expect(u >= 0 && u < 1).toBe(true);
    }
  });
});

describe("sampleStep", () => {
  it("makes Python's choice on random logits (temperature, top_k, end masking)", () => {
    for (const c of py.choose) {
      const endId = c.end_id as number;
      const got = sampleStep(0, c.u, c.logits, {
        endId,
        minCodes: c.allow_end ? 0 : 1,
        maxCodes: 1000,
        temperature: c.temperature,
        topK: c.top_k,
        guidance: 1,
      });
      expect(got, JSON.stringify({ u: c.u, t: c.temperature, k: c.top_k })).toBe(c.result);
    }
  });
  it("makes Python's choice with classifier-free guidance (caption row, empty-caption row)", () => {
    expect(py.choose_guided.length).toBeGreaterThan(0);
    for (const c of py.choose_guided) {
      const o = { endId: c.end_id as number, minCodes: c.allow_end ? 0 : 1, maxCodes: 1000, temperature: c.temperature, topK: c.top_k, guidance: c.guidance };
      expect(sampleStep(0, c.u, c.logits, o), JSON.stringify({ u: c.u, g: c.guidance })).toBe(c.result);
    }
    // the mix is not the caption's row alone: some case decides otherwise than sampling row 0 unguided
    const differs = py.choose_guided.some((c: { logits: number[]; end_id: number; allow_end: boolean; temperature: number; top_k: number; u: number; result: number }) =>
      sampleStep(0, c.u, c.logits.slice(0, c.logits.length / 2), { endId: c.end_id, minCodes: c.allow_end ? 0 : 1, maxCodes: 1000, temperature: c.temperature, topK: c.top_k, guidance: 1 }) !== c.result);
    expect(differs).toBe(true);
    expect(() => sampleStep(0, 0.5, [0, 1, 2], { endId: 0, minCodes: 0, maxCodes: 9, temperature: 1, topK: 0, guidance: 2 })).toThrow(/two rows/);
  });
  it("never samples end before min_codes and forces it at max_codes", () => {
    const logits = [0, 0, 50]; // end (2) dominates
    const o = { endId: 2, minCodes: 3, maxCodes: 5, temperature: 1, topK: 0, guidance: 1 };
    for (let i = 0; i < 3; i++) expect(sampleStep(i, 0.5, logits, o)).not.toBe(2);
    expect(sampleStep(3, 0.5, logits, o)).toBe(2);
    expect(sampleStep(5, 0.0, [50, 0, -50], o)).toBe(2);
  });
});

describe("sampleTokens", () => {
  it("reproduces Python's token sequences over a fixed pseudo-model", async () => {
    const { K, table, cases } = py.runs as { K: number; table: number[][][]; cases: { seed: number; min_codes: number; max_codes: number; top_k: number; tokens: number[] }[] };
    for (const c of cases) {
      const got = await sampleTokens(c.seed, async (i, codes) => table[i === 0 ? K : codes[i - 1]][i], {
        endId: K,
        minCodes: c.min_codes,
        maxCodes: c.max_codes,
        temperature: 1,
        topK: c.top_k,
        guidance: 1,
      });
      // Python passes prev = -1 at position 0, i.e. table[-1] = the last row (K)
      expect(got, JSON.stringify(c)).toEqual(c.tokens);
    }
  });
  it("reproduces Python's token sequences at other temperatures (the app's variety, fixtures/variety.json)", async () => {
    const v = JSON.parse(readFileSync(new URL("./fixtures/variety.json", import.meta.url), "utf8"));
    const { K, table, cases } = v.runs as { K: number; table: number[][][]; cases: { seed: number; temperature: number; min_codes: number; max_codes: number; top_k: number; tokens: number[] }[] };
    expect(new Set(cases.map((c) => c.temperature)).size).toBeGreaterThan(3);
    for (const c of cases) {
      const o = { endId: K, minCodes: c.min_codes, maxCodes: c.max_codes, temperature: c.temperature, topK: c.top_k, guidance: 1 };
      expect(await sampleTokens(c.seed, async (i, codes) => table[i === 0 ? K : codes[i - 1]][i], o), JSON.stringify({ ...c, tokens: undefined })).toEqual(c.tokens);
    }
    // the temperature matters: the same seed and settings give other tokens at another temperature
    const key = (c: (typeof cases)[number]) => `${c.seed} ${c.min_codes} ${c.max_codes} ${c.top_k}`;
    const by = new Map<string, Set<string>>();
    for (const c of cases) by.set(key(c), (by.get(key(c)) ?? new Set()).add(c.tokens.join()));
    expect([...by.values()].some((t) => t.size > 1)).toBe(true);
  });
  it("stops when superseded", async () => {
    let calls = 0;
    const got = await sampleTokens(1, async () => (calls++, [0, 0, -100]), { endId: 2, minCodes: 0, maxCodes: 49, temperature: 1, topK: 0, guidance: 1 }, () => calls >= 3);
    expect(got).toBeNull();
    expect(calls).toBe(3);
  });
});

// the residual codes' draw (docs/contract.md "Residual codes"; Python residual_sample.draw); the
// whole residual path against Python's codes: pipeline.test.ts on fixtures/residual
describe("residualRng and residualStep", () => {
  it("the residual stream is Mulberry32 of (seed mod 2^32) XOR 2^31", () => {
    for (const seed of [0, 7, 2 ** 31, 2 ** 32 - 1, 2 ** 32 + 9, -1]) {
      const a = residualRng(seed);
      const b = new Mulberry32(Number((BigInt.asUintN(32, BigInt(seed)) ^ 0x80000000n)));
      expect([0, 1, 2].map(() => a.nextUint32()), `seed ${seed}`).toEqual([0, 1, 2].map(() => b.nextUint32()));
    }
    expect(residualRng(9).next()).not.toBe(new Mulberry32(9).next());
  });
  it("draws with nothing masked (index 0 is a code, not end), as the base draw otherwise", () => {
    const x = [5, 0, 0, 0];
    expect(residualStep(0.1, x, { temperature: 1, topK: 0, guidance: 1 })).toBe(0);
    const uniform = [0, 0, 0, 0, 0, 0, 0, 0];
    for (const u of [0, 0.124, 0.126, 0.5, 0.999]) expect(residualStep(u, uniform, { temperature: 1, topK: 0, guidance: 1 })).toBe(Math.floor(u * 8));
    const y = [0.3, -1.2, 2.5, 0.9, 1.1];
    for (const o of [{ temperature: 0.7, topK: 0, guidance: 1 }, { temperature: 1, topK: 2, guidance: 1 }]) {
      for (const u of [0.05, 0.4, 0.95]) expect(residualStep(u, y, o)).toBe(sampleStep(0, u, y, { endId: 0, minCodes: 0, maxCodes: 1000, ...o }));
    }
  });
  it("temperature 0 is the first maximum, of the guided mix when guided; u plays no part", () => {
    const o = { temperature: 0, topK: 0, guidance: 1 };
    expect(residualStep(0.99, [1, 3, 3, 2], o)).toBe(1);
    expect(residualStep(0.0, [1, 3, 3, 2], o)).toBe(1);
    // the caption's row, then the empty caption's: x = x_u + g (x_c - x_u); g = 2: [0, 2, 4]
    const rows = [0, 3, 2, /* empty */ 0, 4, 0];
    expect(residualStep(0.5, rows, { ...o, guidance: 2 })).toBe(2);
    expect(residualStep(0.5, rows.slice(0, 3), o)).toBe(1); // the caption alone
  });
});
