// Rebuilds prepared graphs' fp32 weights (src/prepared.ts `fp32Weights`) on a thread of its own, so
// that on two cores the next graph's weights are made while onnxruntime opens the graph before.
import { fp32Weights, type WeightsBlock } from "./prepared";

export interface RebuildRequest {
  id: number;
  weights: ArrayBuffer;
  blocks: WeightsBlock[];
}
export type RebuildReply = { id: number; fp32: Float32Array } | { id: number; error: string };

self.onmessage = (e: MessageEvent<RebuildRequest>) => {
  const { id, weights, blocks } = e.data;
  let reply: RebuildReply;
  try {
    reply = { id, fp32: fp32Weights(new Uint8Array(weights), blocks) };
  } catch (err) {
    reply = { id, error: (err as Error).message ?? String(err) };
  }
  (self as unknown as Worker).postMessage(reply, "fp32" in reply ? [reply.fp32.buffer] : []);
};
