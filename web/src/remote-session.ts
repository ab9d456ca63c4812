// An onnxruntime-web session that lives in a session worker (session-worker.ts): `run` has the
// shape pipeline.ts needs (feeds in, outputs out), so the pipeline does not know where it runs.
import type * as ortTypes from "onnxruntime-web";
import type { FromSessionWorker, ToSessionWorker, WireTensor } from "./session-protocol";

type Ort = typeof ortTypes;
type Tensor = ortTypes.Tensor;

export class RemoteSession {
  /** The session worker's WASM memory, as of its last answer (bytes). */
  wasmBytes = 0;
  private next = 0;
  private readonly waiting = new Map<number, { resolve: (o: Record<string, Tensor>) => void; reject: (e: Error) => void }>();

  private constructor(
    private readonly ort: Ort,
    private readonly worker: Worker,
  ) {
    worker.onerror = (ev) => {
      for (const w of this.waiting.values()) w.reject(new Error(`the session worker stopped: ${ev.message || "unknown error"}`));
      this.waiting.clear();
    };
    worker.onmessage = (ev: MessageEvent<FromSessionWorker>) => {
      const m = ev.data;
      if (m.type === "opened") return;
      const w = m.id === null ? undefined : this.waiting.get(m.id);
      if (!w || m.id === null) return;
      this.waiting.delete(m.id);
      if (m.type === "error") return w.reject(new Error(m.message));
      if (m.type === "result") {
        this.wasmBytes = m.wasmBytes;
        const out: Record<string, Tensor> = {};
        for (const [k, t] of Object.entries(m.outputs)) out[k] = new this.ort.Tensor(t.type, t.data as never, t.dims);
        w.resolve(out);
      }
    };
  }

  /** Creates the session in a just-started session worker from `model` (transferred, so detached
   *  here). The caller starts the worker: `new Worker(new URL("./session-worker.ts", import.meta.url),
   *  { type: "module" })` written out is what Vite bundles as a worker. */
  static open(ort: Ort, worker: Worker, model: ArrayBuffer, threads: number): Promise<RemoteSession> {
    return new Promise((resolve, reject) => {
      worker.onerror = (ev) => reject(new Error(ev.message || "the session worker could not start"));
      worker.onmessage = (ev: MessageEvent<FromSessionWorker>) => {
        const m = ev.data;
        if (m.type === "opened") {
          const s = new RemoteSession(ort, worker);
          s.wasmBytes = m.wasmBytes;
          resolve(s);
        } else if (m.type === "error") {
          worker.terminate();
          reject(new Error(m.message));
        }
      };
      const msg: ToSessionWorker = { type: "open", model, threads };
      worker.postMessage(msg, [model]);
    });
  }

  run(feeds: Record<string, Tensor>): Promise<Record<string, Tensor>> {
    const id = this.next++;
    const wire: Record<string, WireTensor> = {};
    for (const [k, t] of Object.entries(feeds)) wire[k] = { type: t.type as WireTensor["type"], data: t.data as WireTensor["data"], dims: [...t.dims] };
    return new Promise((resolve, reject) => {
      this.waiting.set(id, { resolve, reject });
      const msg: ToSessionWorker = { type: "run", id, feeds: wire };
      this.worker.postMessage(msg); // copied, not transferred: the caller keeps its tensors
    });
  }
}
