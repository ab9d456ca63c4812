// src/prepared.ts: a prepared graph's weights rebuilt from its weights file (docs/contract.md
// "Prepared graphs"), exactly as fp32 arithmetic gives them; a file that does not match its blocks
// is refused by name.
import { describe, expect, it } from "vitest";
import { readFileSync } from "node:fs";
import { ManifestError, parseManifest } from "../src/manifest";
import { blockBytes, fp32Weights, halfToFloat, type WeightsBlock } from "../src/prepared";

/** A weights file of the given parts, each padded to 4 bytes. */
function file(parts: ArrayBufferView[]): Uint8Array {
  const n = parts.reduce((s, p) => s + p.byteLength + ((4 - (p.byteLength % 4)) % 4), 0);
  const out = new Uint8Array(n);
  let o = 0;
  for (const p of parts) {
    out.set(new Uint8Array(p.buffer, p.byteOffset, p.byteLength), o);
    o += p.byteLength + ((4 - (p.byteLength % 4)) % 4);
  }
  return out;
}

describe("fp32Weights", () => {
  it("gives q * s rounded once to fp32 for int8 blocks (scales over the middle axis) and widens fp16", () => {
    const q = Int8Array.from([1, -2, 3, 127, -128, 5, 7, -9, 11, 13, 0, -1, 2, 3, 4]); // (A 1, B 5, C 3)
    const s = Float32Array.from([0.1, 1 / 3, 3.7e-5]);
    const q2 = Int8Array.from([100, -100, 7, 9, 1, 2]); // (A 2, B 3, C 1): a conv weight, one scale per output channel
    const s2 = Float32Array.from([0.017, 1e-3]);
    const h = Uint16Array.from([0x3c00, 0xc000, 0x3555, 0x0001, 0x7bff, 0x8000, 0x03ff]); // 1, -2, 0.333, 2^-24, 65504, -0, subnormal
    const blocks: WeightsBlock[] = [{ kind: "i8", shape: [1, 5, 3] }, { kind: "f16", shape: [7] }, { kind: "i8", shape: [2, 3, 1] }];
    const w = fp32Weights(file([q, s, h, q2, s2]), blocks);
    const want = [...Array.from(q, (v, i) => Math.fround(v * s[i % 3]!)), 1, -2, Math.fround(0.333251953125), 2 ** -24, 65504, -0, 1023 * 2 ** -24, ...Array.from(q2, (v, i) => Math.fround(v * s2[Math.floor(i / 3)]!))];
    expect(Array.from(w)).toEqual(want);
    expect(halfToFloat(0x7c00)).toBe(Infinity);
    expect(Number.isNaN(halfToFloat(0x7e00))).toBe(true);
  });

  it("refuses a file its blocks do not describe", () => {
    const blocks: WeightsBlock[] = [{ kind: "i8", shape: [1, 4, 2] }];
    const good = file([new Int8Array(8), new Float32Array(2)]);
    expect(fp32Weights(good, blocks)).toHaveLength(8);
    expect(() => fp32Weights(good.subarray(0, 12), blocks)).toThrow(/reads past the file's 12 bytes/);
    expect(() => fp32Weights(file([new Int8Array(8), new Float32Array(3)]), blocks)).toThrow("the weights file has 20 bytes, its blocks 16");
    expect(() => fp32Weights(good, [{ kind: "i4" as "i8", shape: [1] }])).toThrow(/the kind must be "i8" or "f16"/);
  });
});

describe("blockBytes and the manifest's weights entries", () => {
  it("counts each part 4-byte aligned, and the app refuses blocks that do not add up to the file", () => {
    expect(blockBytes({ kind: "i8", shape: [1, 5, 3] })).toBe(16 + 12); // 15 int8 padded to 16, 3 fp32 scales
    expect(blockBytes({ kind: "f16", shape: [7] })).toBe(16);
    const m = JSON.parse(readFileSync(new URL("../../public/models/manifest.json", import.meta.url), "utf8"));
    if (!m.files.word_kv.weights) return; // an export without --prepare
    expect(() => parseManifest(m)).not.toThrow();
    m.files.word_kv.weights.bytes += 4;
    expect(() => parseManifest(m)).toThrow(ManifestError);
    expect(() => parseManifest(m)).toThrow(/"files\.word_kv\.weights\.blocks" need \d+ bytes/);
  });
});
