// Messages between the inference worker and a session worker (session-worker.ts).

export interface WireTensor {
  type: "float32" | "int64";
  data: Float32Array | BigInt64Array;
  dims: number[];
}

export type ToSessionWorker =
  | { type: "open"; model: ArrayBuffer; threads: number }
  | { type: "run"; id: number; feeds: Record<string, WireTensor> };

export type FromSessionWorker =
  | { type: "opened"; wasmBytes: number }
  | { type: "result"; id: number; outputs: Record<string, WireTensor>; wasmBytes: number }
  | { type: "error"; id: number | null; message: string };
