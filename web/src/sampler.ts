// Seeded sampler (docs/contract.md "Sampler"): Mulberry32 + one draw per step, bit for bit the
// same as Python's attt2m.models.sample for the same logits.

export class Mulberry32 {
  private state: number; // uint32

  constructor(seed: number | bigint) {
    this.state = Number(BigInt.asUintN(32, BigInt(seed))); // seed mod 2^32 (Python semantics)
  }

  /** Next uint32. */
  nextUint32(): number {
    this.state = (this.state + 0x6d2b79f5) >>> 0;
    let t = this.state;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return (t ^ (t >>> 14)) >>> 0;
  }

  /** Next float64 in [0, 1). */
  next(): number {
    return this.nextUint32() / 4294967296;
  }
}

export interface SamplingOptions {
  endId: number; // = K
  minCodes: number;
  maxCodes: number;
  temperature: number;
  topK: number; // 0 = off
  guidance: number; // classifier-free guidance scale, 1 = off
}

/**
 * One sampling decision for step i, given that step's u and logits (K+1), or with guidance != 1
 * two rows (2 (K+1)): the caption's x_c then the empty caption's x_u, mixed as x_u + g (x_c - x_u)
 * in float64. Returns a code or endId.
 */
export function sampleStep(i: number, u: number, logits: ArrayLike<number>, o: SamplingOptions): number {
  if (i === o.maxCodes) return o.endId;
  const guided = o.guidance !== 1;
  const n = guided ? logits.length / 2 : logits.length;
  if (!Number.isInteger(n)) throw new Error(`sampler: guidance ${o.guidance} needs two rows of logits, got ${logits.length} values`);
  const x = new Float64Array(n);
  if (guided) for (let j = 0; j < n; j++) x[j] = logits[n + j] + o.guidance * (logits[j] - logits[n + j]);
  else for (let j = 0; j < n; j++) x[j] = logits[j];
  if (i < o.minCodes) x[o.endId] = -Infinity;
  if (o.temperature !== 1) for (let j = 0; j < n; j++) x[j] = x[j] / o.temperature;
  if (o.topK > 0) {
    const sorted = Float64Array.from(x).sort().reverse(); // descending
    const thr = sorted[Math.min(o.topK, n) - 1];
    for (let j = 0; j < n; j++) if (x[j] < thr) x[j] = -Infinity;
  }
  let max = -Infinity;
  for (let j = 0; j < n; j++) if (x[j] > max) max = x[j];
  const c = new Float64Array(n);
  let acc = 0;
  let lastPositive = -1;
  for (let j = 0; j < n; j++) {
    const p = Math.exp(x[j] - max);
    if (p > 0) lastPositive = j;
    acc += p;
    c[j] = acc;
  }
  const target = u * acc;
  for (let j = 0; j < n; j++) if (c[j] > target) return j;
  return lastPositive;
}

/** Logits of step i (K+1 values; 2 (K+1) when guided) given the codes so far; async so it can call onnxruntime. */
export type StepFn = (i: number, codes: readonly number[]) => Promise<ArrayLike<number>>;

/**
 * The whole sampling loop: one u per step (drawn first, even when the outcome is forced),
 * stops at end (not included) or after maxCodes codes. `shouldStop` lets a superseding request
 * abandon the loop between steps.
 */
export async function sampleTokens(
  seed: number | bigint,
  step: StepFn,
  o: SamplingOptions,
  shouldStop: () => boolean = () => false,
): Promise<number[] | null> {
  const rng = new Mulberry32(seed);
  const codes: number[] = [];
  for (let i = 0; ; i++) {
    const u = rng.next();
    if (i === o.maxCodes) break;
    const logits = await step(i, codes);
    if (shouldStop()) return null;
    const code = sampleStep(i, u, logits, o);
    if (code === o.endId) break;
    codes.push(code);
  }
  return codes;
}

export interface ResidualOptions {
  temperature: number; // 0 = argmax (the u is still drawn)
  topK: number; // 0 = off
  guidance: number; // 1 = off; else two rows (caption, empty caption)
}

/** The residual stream's Mulberry32 state for the base sampler's seed: (seed mod 2^32) XOR 2^31 (docs/contract.md "Residual codes"). */
export function residualRng(seed: number | bigint, seedXor = 0x80000000): Mulberry32 {
  return new Mulberry32((Number(BigInt.asUintN(32, BigInt(seed))) ^ seedXor) >>> 0);
}

/**
 * One residual code from its logits (K_res, or guided 2 K_res: the caption's row then the empty
 * caption's) and its u: Python's attt2m.models.residual_sample.draw. Temperature 0 is the first
 * index of the (mixed) maximum; otherwise the base sampler's draw with nothing masked (a residual
 * layer has no end: `choose(end_id=0, allow_end=True)`).
 */
export function residualStep(u: number, logits: ArrayLike<number>, o: ResidualOptions): number {
  if (o.temperature === 0) {
    const guided = o.guidance !== 1;
    const n = guided ? logits.length / 2 : logits.length;
    let best = 0;
    let max = -Infinity;
    for (let j = 0; j < n; j++) {
      const x = guided ? logits[n + j] + o.guidance * (logits[j] - logits[n + j]) : logits[j];
      if (x > max) {
        max = x;
        best = j;
      }
    }
    return best;
  }
  return sampleStep(0, u, logits, { endId: 0, minCodes: 0, maxCodes: -1, temperature: o.temperature, topK: o.topK, guidance: o.guidance });
}
