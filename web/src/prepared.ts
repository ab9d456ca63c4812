// Opening a graph in onnxruntime-web. A prepared graph (docs/contract.md "Prepared graphs"; Python:
// attt2m.export.prepare) is onnxruntime's own optimised graph: it opens with the optimiser off, and
// its folded fp32 weights are external data, rebuilt here from its weights file, bit for bit the
// values onnxruntime would fold from the exported graph. Any other graph opens as exported, with
// every optimisation.
import type * as Ort from "onnxruntime-web";

/** kind i8, shape [A, B, C]: q int8 (A, B, C) then s fp32 (A, C), w = q * s; kind f16, shape [n]: n fp16 values. */
export interface WeightsBlock {
  kind: "i8" | "f16";
  shape: number[];
}

export interface GraphWeights {
  path: string;
  bytes: number;
  sha256: string;
  /** the external-data location the graph names */
  external: string;
  blocks: WeightsBlock[];
}

const pad4 = (n: number): number => (4 - (n % 4)) % 4;

/** A block's bytes in the weights file, each part 4-byte aligned. */
export function blockBytes(b: WeightsBlock): number {
  const n = b.shape.reduce((x, y) => x * y, 1);
  return b.kind === "i8" ? n + pad4(n) + 4 * b.shape[0]! * b.shape[2]! : 2 * n + pad4(2 * n);
}

/** fp16 bits -> the number (exact in fp32). */
export function halfToFloat(h: number): number {
  const sign = h & 0x8000 ? -1 : 1;
  const e = (h >> 10) & 31;
  const m = h & 1023;
  if (e === 0) return sign * m * 2 ** -24;
  if (e === 31) return m ? NaN : sign * Infinity;
  return sign * (1024 + m) * 2 ** (e - 25);
}

/** The graph's external fp32 weights, in its blocks' order, from the weights file. */
export function fp32Weights(weights: Uint8Array, blocks: WeightsBlock[]): Float32Array {
  let n = 0;
  for (const b of blocks) n += b.shape.reduce((x, y) => x * y, 1);
  const out = new Float32Array(n);
  let p = 0; // byte offset in the weights file
  let o = 0; // entry offset in out
  for (const b of blocks) {
    if ((b.kind === "i8" || b.kind === "f16") && p + blockBytes(b) > weights.byteLength) {
      throw new Error(`weights block ${JSON.stringify(b)} reads past the file's ${weights.byteLength} bytes`);
    }
    if (b.kind === "i8") {
      const [A, B, C] = b.shape as [number, number, number];
      const m = A * B * C;
      out.set(new Int8Array(weights.buffer, weights.byteOffset + p, m), o); // int8 -> fp32, exact
      p += m + pad4(m);
      const s = new Float32Array(weights.slice(p, p + 4 * A * C).buffer);
      p += 4 * A * C;
      // q * s: a product of an int8 and an fp32 is exact in float64, rounded once to fp32 on the store
      if (C === 1) {
        for (let a = 0; a < A; a++) for (let j = o + a * B, e = j + B, sc = s[a]!; j < e; j++) out[j]! *= sc;
      } else {
        for (let a = 0; a < A; a++) {
          for (let r = o + a * B * C, e = r + B * C, so = a * C; r < e; r += C) for (let c = 0; c < C; c++) out[r + c]! *= s[so + c]!;
        }
      }
      o += m;
    } else if (b.kind === "f16") {
      const n16 = b.shape[0]!;
      const v = new Uint16Array(weights.slice(p, p + 2 * n16).buffer);
      for (let i = 0; i < n16; i++) out[o + i] = halfToFloat(v[i]!);
      p += 2 * n16 + pad4(2 * n16);
      o += n16;
    } else {
      throw new Error(`weights block ${JSON.stringify(b)}: the kind must be "i8" or "f16"`);
    }
  }
  if (p !== weights.byteLength) throw new Error(`the weights file has ${weights.byteLength} bytes, its blocks ${p}`);
  return out;
}

/** A session of a graph file (its bytes): prepared, with its weights entry and the fp32 values
 * `fp32Weights` rebuilt from its weights file, or as exported. */
export function openGraph(ort: typeof Ort, graph: Uint8Array, prepared?: { entry: GraphWeights; fp32: Float32Array }): Promise<Ort.InferenceSession> {
  if (!prepared) return ort.InferenceSession.create(graph, { executionProviders: ["wasm"], graphOptimizationLevel: "all" });
  const w = prepared.fp32;
  return ort.InferenceSession.create(graph, {
    executionProviders: ["wasm"],
    graphOptimizationLevel: "disabled",
    externalData: [{ path: prepared.entry.external, data: new Uint8Array(w.buffer, w.byteOffset, w.byteLength) }],
  });
}
