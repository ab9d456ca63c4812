// One onnxruntime-web session in a worker of its own, so that two sessions can be created at the
// same time on two cores (ORT's WASM runs on the thread that calls it). The inference worker
// (worker.ts) starts this one for the text encoder and talks to it through `RemoteSession`
// (remote-session.ts). Messages: session-protocol.ts.
import * as ort from "onnxruntime-web/wasm";
import ortWasmUrl from "onnxruntime-web/ort-wasm-simd-threaded.wasm?url";
import ortMjsUrl from "onnxruntime-web/ort-wasm-simd-threaded.mjs?url";
import type { FromSessionWorker, ToSessionWorker, WireTensor } from "./session-protocol";

const post = (m: FromSessionWorker, transfer: Transferable[] = []): void => (self as unknown as Worker).postMessage(m, transfer);

// ORT's WebAssembly.Memory, for the memory report (as in worker.ts)
const memories: WebAssembly.Memory[] = [];
for (const name of ["instantiate", "instantiateStreaming"] as const) {
  const original = (WebAssembly[name] as (m: unknown, imports?: WebAssembly.Imports) => Promise<unknown>).bind(WebAssembly);
  (WebAssembly as Record<string, unknown>)[name] = (m: unknown, imports?: WebAssembly.Imports) => {
    for (const mod of Object.values(imports ?? {})) for (const v of Object.values(mod)) if (v instanceof WebAssembly.Memory) memories.push(v);
    return original(m, imports);
  };
}
const wasmBytes = (): number => memories.reduce((s, m) => s + m.buffer.byteLength, 0);

let session: ort.InferenceSession | null = null;

const toTensor = (w: WireTensor): ort.Tensor => new ort.Tensor(w.type, w.data as never, w.dims);

async function handle(msg: ToSessionWorker): Promise<void> {
  if (msg.type === "open") {
    try {
      ort.env.wasm.wasmPaths = { mjs: ortMjsUrl, wasm: ortWasmUrl };
      ort.env.wasm.numThreads = msg.threads;
      session = await ort.InferenceSession.create(new Uint8Array(msg.model), { executionProviders: ["wasm"], graphOptimizationLevel: "all" });
      post({ type: "opened", wasmBytes: wasmBytes() });
    } catch (e) {
      post({ type: "error", id: null, message: String((e as Error).message ?? e) });
    }
    return;
  }
  try {
    if (!session) throw new Error("the session is not open");
    const feeds: Record<string, ort.Tensor> = {};
    for (const [k, w] of Object.entries(msg.feeds)) feeds[k] = toTensor(w);
    const out = await session.run(feeds);
    const outputs: Record<string, WireTensor> = {};
    const transfer: Transferable[] = [];
    for (const [k, t] of Object.entries(out)) {
      const data = (t.data as Float32Array).slice(); // a copy out of the WASM heap, transferable
      outputs[k] = { type: t.type as WireTensor["type"], data, dims: [...t.dims] };
      transfer.push(data.buffer);
      t.dispose();
    }
    post({ type: "result", id: msg.id, outputs, wasmBytes: wasmBytes() }, transfer);
  } catch (e) {
    post({ type: "error", id: msg.id, message: String((e as Error).message ?? e) });
  }
}

self.onmessage = (ev: MessageEvent<ToSessionWorker>): void => void handle(ev.data);
