// Prompt -> motion with the exported graphs (docs/contract.md "ONNX graphs"): tokenise, text
// encoder, the words' cross-attention keys/values (word_kv, once per prompt), the KV-cache
// generator step driven by the seeded sampler, with a residual generator its R passes
// (residual_step, docs/contract.md "Residual codes"), VQ decoder, recovery.
// Free of any worker or DOM code, so the unit tests run it in Node against golden.json.
import type * as ortTypes from "onnxruntime-web";
import type { Manifest } from "./manifest";
import type { Motion } from "./protocol";
import type { PromptTokenizer } from "./text";
import { residualRng, residualStep, sampleTokens } from "./sampler";
import { motionJoints } from "./recovery";

type Ort = typeof ortTypes;
type Session = ortTypes.InferenceSession;
type Tensor = ortTypes.Tensor;

export interface Sessions {
  textEncoder: Session;
  wordKv: Session;
  generatorStep: Session;
  vqDecoder: Session;
  residualStep?: Session; // residual_step.onnx, when the manifest has a residual generator
  /** generator_prefill.onnx, when the manifest has it (read only when a segment has a prefix, so
   * the worker opens it then): a timeline segment's prefix in one run; without it the prefix is
   * stepped. */
  generatorPrefill?: Promise<Session>;
}

export interface RunHooks {
  shouldStop?: () => boolean; // checked between steps: a superseded request stops early
  onStep?: (step: number, prompt: number) => void; // prompt: index of the first prompt of the running batch
}

/** A timeline segment's sampling (continuation.ts segmentPlan / segmentPrefix): the codes it
 * continues (the motion's last L codes, then end; [] = none) and its limits on new codes. */
export interface Continuation {
  prefix: readonly number[];
  minCodes: number;
  maxCodes: number;
}

const f32 = (t: Tensor): Float32Array => t.data as Float32Array;

/** A prompt's text features (encode). */
export interface Encoded {
  text: string;
  pieces: string[];
  truncated: boolean;
  sentence: Float32Array; // (384,)
  words: Float32Array; // (N, 384)
  encodeMs: number;
}

export class MotionGenerator {
  constructor(
    private readonly ort: Ort,
    readonly manifest: Manifest,
    readonly tokenizer: PromptTokenizer,
    private readonly s: Sessions,
  ) {}

  /** codes: a fixed number of codes (min = max), null = the manifest's min_codes..max_codes;
   * guidance: the classifier-free guidance scale, null = the manifest's (1 = none);
   * temperature: the sampling temperature (the app's "variety"), null = the manifest's. */
  async generate(text: string, seed: number, codes: number | null, hooks: RunHooks = {}, guidance: number | null = null, temperature: number | null = null): Promise<Motion | null> {
    const r = await this.generateMany([text], seed, codes, hooks, guidance, temperature);
    return r && r[0];
  }

  /**
   * Several prompts with the same seed (the compare view), or with a seed each (`seed` an array:
   * the samples view, one prompt with seeds s..s+3). Prompts with the same number of word
   * pieces run as one batch through word_kv and generator_step (rows of a batch equal the
   * prompt run alone bit for bit: measured in onnxruntime-web, docs/bench.md); prompts of other
   * lengths run in their own batches, since padding the words changes the attention's rounding.
   */
  async generateMany(texts: readonly string[], seed: number | readonly number[], codes: number | null, hooks: RunHooks = {}, guidance: number | null = null, temperature: number | null = null): Promise<Motion[] | null> {
    const seeds = typeof seed === "number" ? texts.map(() => seed) : [...seed];
    if (seeds.length !== texts.length) throw new Error(`${seeds.length} seeds for ${texts.length} prompts`);
    const g = guidance ?? this.manifest.sampling.guidance;
    if (!(g >= 0)) throw new Error(`guidance must be a number >= 0, got ${guidance}`);
    const temp = temperature ?? this.manifest.sampling.temperature;
    if (!(temp > 0 && Number.isFinite(temp))) throw new Error(`the variety (sampling temperature) must be a number > 0, got ${temperature}`);
    const stop = hooks.shouldStop ?? (() => false);
    const enc: Encoded[] = [];
    const seen = new Map<string, Encoded>(); // a prompt given twice (the samples view) is encoded once
    for (const t of texts) {
      const e = seen.get(t) ?? (await this.encode(t));
      seen.set(t, e);
      enc.push(e);
      if (stop()) return null;
    }
    const groups = new Map<number, number[]>(); // N -> prompt indices, in order
    enc.forEach((e, k) => groups.set(e.words.length, [...(groups.get(e.words.length) ?? []), k]));
    const out: Motion[] = new Array(texts.length);
    for (const idx of [...groups.values()].sort((a, b) => a[0] - b[0])) {
      const t1 = performance.now();
      const res = await this.sampleBatch(idx.map((k) => enc[k]), idx.map((k) => seeds[k]), codes, g, temp, stop, (step) => hooks.onStep?.(step, idx[0]));
      if (res === null) return null;
      const generateMs = performance.now() - t1;
      for (let j = 0; j < idx.length; j++) {
        const e = enc[idx[j]];
        if (res[j].tokens.length === 0) throw new Error(`the model ended at once for this prompt (seed ${seeds[idx[j]]}): try another seed or set a length`);
        const m = await this.finish(e, seeds[idx[j]], g, temp, res[j].tokens, res[j].rows, generateMs, stop);
        if (m === null || stop()) return null;
        out[idx[j]] = m;
      }
    }
    return out;
  }

  /** Tokeniser + text encoder: the sentence feature and the word pieces' features. */
  async encode(text: string): Promise<Encoded> {
    const { ort, manifest: mf } = this;
    const t0 = performance.now();
    const enc = this.tokenizer.encode(text);
    const N = enc.pieces.length;
    if (N === 0) throw new Error("the prompt has no words the tokenizer can read");
    const L = enc.ids.length;
    const te = await this.s.textEncoder.run({
      input_ids: new ort.Tensor("int64", BigInt64Array.from(enc.ids, BigInt), [1, L]),
      attention_mask: new ort.Tensor("int64", new BigInt64Array(L).fill(1n), [1, L]),
    });
    const E = mf.text.dim;
    const sentence = f32(te.sentence_feature).slice(0, E); // (384,)
    const words = f32(te.word_features).slice(E, E * (L - 1)); // (N, 384): CLS/SEP dropped
    return { text, pieces: enc.pieces, truncated: enc.truncated, sentence, words, encodeMs: performance.now() - t0 };
  }

  /**
   * The KV-cache step loop for B prompts of the same word-piece count N at once: word_kv once,
   * then one generator_step run per position for all rows, each row driven by its own sampler
   * (seeds[b]). A row that has ended is fed a dummy code until the others end. With
   * classifier-free guidance (guidance != 1) the batch has B more rows, the
   * empty caption (zero features, the same N) of each prompt, stepped with that prompt's codes.
   * `cont` (a timeline's segment, timeline-run.ts): every row continues `prefix` (positions
   * 0..P-1 prefilled one at a time, fed prefix[q-1], logits not read, no draw; then step i at
   * position P + i, fed prefix[P-1] at i = 0) and samples minCodes..maxCodes new codes. With
   * generator_prefill.onnx, positions 0..P run at once (the prefix fed at 1..P) and give step 0's logits.
   * -> per row the codes and the cross-attention rows (code k over the pieces, (nL, H, N) each).
   */
  private async sampleBatch(items: Encoded[], seeds: readonly number[], codes: number | null, guidance: number, temperature: number, stop: () => boolean, onStep: (step: number) => void, cont: Continuation | null = null): Promise<{ tokens: number[]; rows: Float32Array[] }[] | null> {
    const { ort, manifest: mf } = this;
    const g = mf.generator;
    const E = mf.text.dim;
    const B = items.length;
    const guided = guidance !== 1;
    const R = guided ? 2 * B : B; // rows B..2B-1: the empty captions
    const N = items[0].words.length / E;
    const [nG, nL, H, Dh, K1] = [g.n_layer_global, g.n_layer_local, g.n_head, g.head_dim, g.end_id + 1];
    const cat = (xs: Float32Array[]): Float32Array => {
      const o = new Float32Array(xs.reduce((n, x) => n + x.length, 0));
      xs.reduce((at, x) => (o.set(x, at), at + x.length), 0);
      return o;
    };
    const empty = (n: number): Float32Array[] => (guided ? [new Float32Array(B * n)] : []);
    const sentence = new ort.Tensor("float32", cat([...items.map((e) => e.sentence), ...empty(E)]), [R, E]);
    const words = new ort.Tensor("float32", cat([...items.map((e) => e.words), ...empty(N * E)]), [R, N, E]);
    const wordMask = new ort.Tensor("float32", new Float32Array(R * N).fill(1), [R, N]);
    const { word_key: wordKey, word_value: wordValue } = await this.s.wordKv.run({ words }); // (nL, R, H, N, Dh), the same at every step
    let pastKey: Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, R, H, 0, Dh]);
    let pastValue: Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, R, H, 0, Dh]);
    const rows: Float32Array[][] = items.map(() => []);
    const code = new BigInt64Array(R);
    const prefix = cont?.prefix ?? [];
    const P = prefix.length; // step i runs at position P + i
    const first = P ? prefix[P - 1] : 0; // what step 0 is fed (ignored at position 0)

    let stepZero: Float32Array | null = null; // step 0's logits when generator_prefill ran positions 0..P

    // one batched run for the codes in `prev` (null: a row that is not stepping, fed code 0);
    // prefill: position i of the prefix, every row fed prefix[i - 1]
    const run = async (i: number, prev: (readonly number[] | null)[], prefill = false): Promise<Float32Array> => {
      if (i === 0 && !prefill && stepZero) {
        onStep(0);
        return stepZero;
      }
      prev.forEach((c, b) => (code[b] = code[guided ? B + b : b] = BigInt(prefill ? (i > 0 ? prefix[i - 1] : 0) : c ? (i > 0 ? c[i - 1] : first) : 0)));
      const out = await this.s.generatorStep.run({
        code: new ort.Tensor("int64", code.slice(), [R, 1]),
        position: new ort.Tensor("int64", BigInt64Array.of(BigInt(prefill ? i : P + i)), [1]),
        sentence,
        word_key: wordKey,
        word_value: wordValue,
        word_mask: wordMask,
        past_key: pastKey,
        past_value: pastValue,
      });
      pastKey.dispose();
      pastValue.dispose();
      pastKey = out.present_key; // (nG, R, H, i+1, Dh)
      pastValue = out.present_value;
      if (prefill) return f32(out.logits); // not read
      if (i > 0) {
        const ca = f32(out.cross_attention); // (nL, R, H, N)
        prev.forEach((c, b) => {
          if (!c) return;
          const r = new Float32Array(nL * H * N);
          for (let l = 0; l < nL; l++) r.set(ca.subarray((l * R + b) * H * N, (l * R + b + 1) * H * N), l * H * N);
          rows[b].push(r);
        });
      }
      onStep(i);
      return f32(out.logits); // (R, K+1)
    };
    // row b's logits for the sampler: (K+1), or guided its caption row then its empty caption's
    const rowLogits = (logits: Float32Array, b: number): Float32Array => {
      if (!guided) return logits.subarray(b * K1, (b + 1) * K1);
      const x = new Float32Array(2 * K1);
      x.set(logits.subarray(b * K1, (b + 1) * K1));
      x.set(logits.subarray((B + b) * K1, (B + b + 1) * K1), K1);
      return x;
    };

    // the samplers call step(i) in lockstep: the batch runs once every active row is waiting
    const waiting: ({ i: number; prev: readonly number[]; resolve: (x: Float32Array) => void; reject: (e: unknown) => void } | null)[] = items.map(() => null);
    const active = new Set(items.map((_, b) => b));
    const flush = (): void => {
      if (active.size === 0 || [...active].some((b) => !waiting[b])) return;
      const calls = waiting.slice();
      waiting.fill(null);
      const i = calls.find((c) => c)!.i;
      run(i, calls.map((c) => c && c.prev)).then(
        (logits) => calls.forEach((c, b) => c?.resolve(rowLogits(logits, b))),
        (e: unknown) => calls.forEach((c) => c?.reject(e)),
      );
    };
    const prefillSession = P ? await this.s.generatorPrefill : undefined;
    if (prefillSession) {
      // positions 0..P in one run: the cache and step 0's logits, as P + 1 steps leave them
      const fed = new BigInt64Array(R * P);
      for (let r = 0; r < R; r++) for (let q = 0; q < P; q++) fed[r * P + q] = BigInt(prefix[q]);
      const out = await prefillSession.run({ codes: new ort.Tensor("int64", fed, [R, P]), sentence, word_key: wordKey, word_value: wordValue, word_mask: wordMask });
      pastKey.dispose();
      pastValue.dispose();
      pastKey = out.present_key; // (nG, R, H, P+1, Dh)
      pastValue = out.present_value;
      stepZero = f32(out.logits); // (R, K+1)
      if (stop()) return null;
    } else {
      for (let q = 0; q < P; q++) {
        await run(q, items.map(() => null), true);
        if (stop()) return null;
      }
    }
    const opts = { endId: g.end_id, minCodes: cont?.minCodes ?? codes ?? mf.sampling.min_codes, maxCodes: cont?.maxCodes ?? codes ?? g.max_codes, temperature, topK: mf.sampling.top_k, guidance };
    const tokens = await Promise.all(
      items.map((_, b) =>
        sampleTokens(seeds[b], (i, prev) => new Promise<Float32Array>((resolve, reject) => ((waiting[b] = { i, prev, resolve, reject }), flush())), opts, stop).finally(() => {
          active.delete(b);
          flush();
        }),
      ),
    );
    if (tokens.some((t) => t === null)) return null;
    const done = tokens as number[][];
    // a row stopped by the length limit has no attention for its last code yet: one more step at
    // position P + its codes (<= max_codes: pos_emb has max_codes + 1 rows), for those rows only
    const short = done.map((t, b) => (t.length > 0 && rows[b].length < t.length ? t : null));
    if (short.some((t) => t)) await run(short.find((t) => t)!.length, short);
    if (stop()) return null;
    return done.map((t, b) => ({ tokens: t, rows: rows[b] }));
  }

  /**
   * Every layer's codes of one motion (M x (1 + R), column 0 = `tokens`) with the residual
   * generator, exactly as Python's attt2m.models.residual_sample.sample_residual draws them: one
   * Mulberry32 stream per motion (the seed XOR 2^31); pass r = 1..R runs residual_step.onnx once
   * over the whole motion (layer [r], the prompt's sentence and word features, word_mask and
   * code_mask all ones; guided: a second row, the empty caption), then for m = 0..M-1 one u and
   * the draw from row m's logits. A motion runs alone (batch rows are not padded to one M, so each
   * is bit for bit its seed's motion). -> null without a residual generator, or when superseded.
   */
  async residualCodes(e: Encoded, seed: number, tokens: number[], stop: () => boolean): Promise<number[][] | null> {
    const { ort, manifest: mf } = this;
    const res = mf.residual;
    if (res === null) return null;
    const session = this.s.residualStep;
    if (!session) throw new Error("the manifest names a residual generator, but residual_step.onnx has no session");
    const { layers: R, codebook_size: K } = res;
    const { temperature, top_k: topK, guidance, seed_xor: seedXor } = res.sampling;
    const M = tokens.length;
    const C = 1 + R;
    const E = mf.text.dim;
    const N = e.words.length / E;
    const guided = guidance !== 1;
    const rows = guided ? 2 : 1; // row 1: the empty caption (zero features, the same N)
    const codes = new BigInt64Array(M * C); // (M, 1 + R); layers >= r are 0 until pass r writes them
    tokens.forEach((c, m) => (codes[m * C] = BigInt(c)));
    const padded = (x: Float32Array): Float32Array => {
      const o = new Float32Array(rows * x.length);
      o.set(x);
      return o;
    };
    const fixed: Record<string, Tensor> = {
      sentence: new ort.Tensor("float32", padded(e.sentence), [rows, E]),
      words: new ort.Tensor("float32", padded(e.words), [rows, N, E]),
      word_mask: new ort.Tensor("float32", new Float32Array(rows * N).fill(1), [rows, N]),
      code_mask: new ort.Tensor("float32", new Float32Array(rows * M).fill(1), [rows, M]),
    };
    const rng = residualRng(seed, seedXor);
    const opts = { temperature, topK, guidance };
    for (let r = 1; r <= R; r++) {
      const batch = new BigInt64Array(rows * M * C);
      for (let b = 0; b < rows; b++) batch.set(codes, b * M * C);
      const all: Record<string, Tensor> = { ...fixed, codes: new ort.Tensor("int64", batch, [rows, M, C]), layer: new ort.Tensor("int64", BigInt64Array.of(BigInt(r)), [1]) };
      const feeds = Object.fromEntries(res.inputs.map((k) => [k, all[k]]));
      const out = await session.run(feeds);
      const logits = f32(out.logits); // (rows, M, K_res)
      if (stop()) return null;
      const x = new Float32Array(rows * K);
      for (let m = 0; m < M; m++) {
        const u = rng.next(); // first, always
        x.set(logits.subarray(m * K, (m + 1) * K));
        if (guided) x.set(logits.subarray((M + m) * K, (M + m + 1) * K), K);
        codes[m * C + r] = BigInt(residualStep(u, x, opts));
      }
      out.logits.dispose();
    }
    return Array.from({ length: M }, (_, m) => Array.from(codes.subarray(m * C, (m + 1) * C), Number));
  }

  /** The residual passes (with a residual generator), VQ decoder, joint recovery and the attention layout of one motion; null when superseded. */
  private async finish(e: Encoded, seed: number, guidance: number, temperature: number, tokens: number[], rows: Float32Array[], generateMs: number, stop: () => boolean): Promise<Motion | null> {
    const { ort, manifest: mf } = this;
    const g = mf.generator;
    const [nL, H] = [g.n_layer_local, g.n_head];
    const N = e.pieces.length;
    const M = tokens.length;
    const t1 = performance.now();
    const residualCodes = await this.residualCodes(e, seed, tokens, stop);
    if (mf.residual !== null && residualCodes === null) return null;
    const t2 = performance.now();
    // a decoder of every layer (code_layers 1 + R) reads codes [1, M, 1 + R], else the base codes [1, M]
    const feeds: Record<string, Tensor> = {
      codes: residualCodes
        ? new ort.Tensor("int64", BigInt64Array.from(residualCodes.flat(), BigInt), [1, M, residualCodes[0].length])
        : new ort.Tensor("int64", BigInt64Array.from(tokens, BigInt), [1, M]),
    };
    // a decoder that reads the caption (FiLM) gets the prompt's sentence feature
    if (mf.decoder.reads_sentence) feeds.sentence = new ort.Tensor("float32", e.sentence, [1, e.sentence.length]);
    const dec = await this.s.vqDecoder.run(feeds);
    const feats = f32(dec.features); // (1, 4M, D), de-normalised in the graph
    const D = mf.skeleton.feature_dim;
    const T = feats.length / D;
    const joints = motionJoints(feats, T, D, mf.skeleton); // (T, J, 3), feet grounded
    const attention = new Float32Array(nL * H * M * N); // (M, nL, H, N) -> (nL, H, M, N)
    for (let k = 0; k < M; k++) for (let l = 0; l < nL; l++) for (let h = 0; h < H; h++) {
      attention.set(rows[k].subarray((l * H + h) * N, (l * H + h + 1) * N), ((l * H + h) * M + k) * N);
    }
    const timings = { encode_ms: e.encodeMs, generate_ms: generateMs + (t2 - t1), decode_ms: performance.now() - t2 };
    return { text: e.text, seed, guidance, temperature, tokens, residualCodes, frames: T, joints, pieces: e.pieces, truncated: e.truncated, attention, timings };
  }

  /** One timeline segment's codes (timeline-run.ts): the step loop for one prompt after `cont`'s
   * prefix, seeded with `seed` (the segment's own stream). -> its codes and their attention rows
   * (code k over the pieces, (nL, H, N) each), or null when superseded. */
  async sampleSegment(e: Encoded, seed: number, cont: Continuation, guidance: number, temperature: number, stop: () => boolean, onStep: (step: number) => void): Promise<{ tokens: number[]; rows: Float32Array[] } | null> {
    const r = await this.sampleBatch([e], [seed], null, guidance, temperature, stop, onStep, cont);
    return r && r[0];
  }

  /** vq_decoder.onnx on M codes (and the sentence feature, for a decoder that reads it) ->
   * de-normalised features (4M, D), flattened. `codes`: M base codes, or M rows of every layer's
   * codes (1 + R each, a residual generator's), as Python's decode_timeline passes them; a decoder
   * of every layer (code_layers > 1) reads base codes as [1, M, 1]. */
  async decodeFeatures(codes: readonly number[] | readonly (readonly number[])[], sentence: Float32Array): Promise<Float32Array> {
    const { ort, manifest: mf } = this;
    const M = codes.length;
    const L = M > 0 && Array.isArray(codes[0]) ? (codes[0] as readonly number[]).length : 0; // 0: base codes
    const flat = L ? (codes as readonly (readonly number[])[]).flat() : (codes as readonly number[]);
    const shape = L ? [1, M, L] : mf.decoder.code_layers > 1 ? [1, M, 1] : [1, M];
    const feeds: Record<string, Tensor> = { codes: new ort.Tensor("int64", BigInt64Array.from(flat, BigInt), shape) };
    if (mf.decoder.reads_sentence) feeds.sentence = new ort.Tensor("float32", sentence, [1, sentence.length]);
    const dec = await this.s.vqDecoder.run(feeds);
    return f32(dec.features).slice();
  }
}
