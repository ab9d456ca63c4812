// Prompt -> motion with the exported graphs (docs/contract.md "ONNX graphs"): tokenise, text
// encoder, the words' cross-attention keys/values (word_kv, once per prompt), the KV-cache
// generator step driven by the seeded sampler, VQ decoder, recovery.
// Free of any worker or DOM code, so the unit tests run it in Node against golden.json.
import type * as ortTypes from "onnxruntime-web";
import type { Manifest } from "./manifest";
import type { Motion } from "./protocol";
import type { PromptTokenizer } from "./text";
import { sampleTokens } from "./sampler";
import { recoverJoints } from "./recovery";

type Ort = typeof ortTypes;
type Session = ortTypes.InferenceSession;
type Tensor = ortTypes.Tensor;

export interface Sessions {
  textEncoder: Session;
  wordKv: Session;
  generatorStep: Session;
  vqDecoder: Session;
}

export interface RunHooks {
  shouldStop?: () => boolean; // checked between steps: a superseded request stops early
  onStep?: (step: number) => void;
}

const f32 = (t: Tensor): Float32Array => t.data as Float32Array;

export class MotionGenerator {
  constructor(
    private readonly ort: Ort,
    readonly manifest: Manifest,
    readonly tokenizer: PromptTokenizer,
    private readonly s: Sessions,
  ) {}

  /** codes: a fixed number of codes (min = max), null = the manifest's min_codes..max_codes. */
  async generate(text: string, seed: number, codes: number | null, hooks: RunHooks = {}): Promise<Motion | null> {
    const { ort, manifest: mf } = this;
    const stop = hooks.shouldStop ?? (() => false);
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
    const sentence = new ort.Tensor("float32", f32(te.sentence_feature).slice(0, E), [1, E]); // (1, 384)
    const words = new ort.Tensor("float32", f32(te.word_features).slice(E, E * (L - 1)), [1, N, E]); // (1, N, 384): CLS/SEP dropped
    const wordMask = new ort.Tensor("float32", new Float32Array(N).fill(1), [1, N]);
    const t1 = performance.now();

    const { word_key: wordKey, word_value: wordValue } = await this.s.wordKv.run({ words }); // (nL, 1, H, N, Dh), the same at every step

    const g = mf.generator;
    const [nG, nL, H, Dh] = [g.n_layer_global, g.n_layer_local, g.n_head, g.head_dim];
    let pastKey: Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
    let pastValue: Tensor = new ort.Tensor("float32", new Float32Array(0), [nG, 1, H, 0, Dh]);
    const rows: Float32Array[] = []; // cross_attention at position p >= 1: code p-1 over the pieces, (nL, 1, H, N)
    const step = async (i: number, prev: readonly number[]): Promise<Float32Array> => {
      const out = await this.s.generatorStep.run({
        code: new ort.Tensor("int64", BigInt64Array.of(BigInt(i === 0 ? 0 : prev[i - 1])), [1, 1]),
        position: new ort.Tensor("int64", BigInt64Array.of(BigInt(i)), [1]),
        sentence,
        word_key: wordKey,
        word_value: wordValue,
        word_mask: wordMask,
        past_key: pastKey,
        past_value: pastValue,
      });
      pastKey.dispose();
      pastValue.dispose();
      pastKey = out.present_key; // (nG, 1, H, i+1, Dh)
      pastValue = out.present_value;
      if (i > 0) rows.push(f32(out.cross_attention).slice());
      hooks.onStep?.(i);
      return f32(out.logits); // (1, K+1)
    };
    const tokens = await sampleTokens(
      seed,
      step,
      { endId: g.end_id, minCodes: codes ?? mf.sampling.min_codes, maxCodes: codes ?? g.max_codes, temperature: mf.sampling.temperature, topK: mf.sampling.top_k },
      stop,
    );
    if (tokens === null) return null;
    const M = tokens.length;
    if (M === 0) throw new Error(`the model ended at once for this prompt (seed ${seed}): try another seed or set a length`);
    if (rows.length < M) await step(M, tokens); // stopped by the length limit: the last code's attention (pos_emb has max_codes + 1 rows)
    if (stop()) return null;
    const t2 = performance.now();
    const dec = await this.s.vqDecoder.run({ codes: new ort.Tensor("int64", BigInt64Array.from(tokens, BigInt), [1, M]) });
    const feats = f32(dec.features); // (1, 4M, D), de-normalised in the graph
    const D = mf.skeleton.feature_dim;
    const T = feats.length / D;
    const joints = recoverJoints(feats, T, D, mf.skeleton.n_joints); // (T, J, 3)
    const attention = new Float32Array(nL * H * M * N); // (M, nL, H, N) -> (nL, H, M, N)
    for (let k = 0; k < M; k++) for (let l = 0; l < nL; l++) for (let h = 0; h < H; h++) {
      attention.set(rows[k].subarray((l * H + h) * N, (l * H + h + 1) * N), ((l * H + h) * M + k) * N);
    }
    const timings = { encode_ms: t1 - t0, generate_ms: t2 - t1, decode_ms: performance.now() - t2 };
    return { text, seed, tokens, frames: T, joints, pieces: enc.pieces, truncated: enc.truncated, attention, timings };
  }
}
