// RemoteSession against a fake session worker: the message protocol (session-protocol.ts), errors
// and a worker that dies with runs in flight. The real worker runs in the e2e suite.
import { describe, expect, it } from "vitest";
import * as ort from "onnxruntime-web";
import { RemoteSession } from "../src/remote-session";
import type { FromSessionWorker, ToSessionWorker } from "../src/session-protocol";

/** A stand-in for `new Worker(...)`: `answer` decides what the "worker" replies to each message. */
class FakeWorker {
  onmessage: ((ev: MessageEvent<FromSessionWorker>) => void) | null = null;
  onerror: ((ev: ErrorEvent) => void) | null = null;
  sent: ToSessionWorker[] = [];
  transferred: Transferable[][] = [];
  terminated = false;
  constructor(private readonly answer: (m: ToSessionWorker) => FromSessionWorker | null) {}
  postMessage(m: ToSessionWorker, transfer: Transferable[] = []): void {
    this.sent.push(m);
    this.transferred.push(transfer);
    const r = this.answer(m);
    if (r) queueMicrotask(() => this.onmessage?.({ data: r } as MessageEvent<FromSessionWorker>));
  }
  terminate(): void {
    this.terminated = true;
  }
  crash(message: string): void {
    this.onerror?.({ message } as ErrorEvent);
  }
}

// doubles every float input: "y" = 2 x, with the input's dims
const doubler = (m: ToSessionWorker): FromSessionWorker | null => {
  if (m.type === "open") return { type: "opened", wasmBytes: 1 << 20 };
  const x = m.feeds.x;
  if (!x) return { type: "error", id: m.id, message: "input 'x' is missing" };
  return { type: "result", id: m.id, outputs: { y: { type: "float32", data: (x.data as Float32Array).map((v) => 2 * v), dims: x.dims } }, wasmBytes: 2 << 20 };
};

const open = (w: FakeWorker) => RemoteSession.open(ort, w as unknown as Worker, new ArrayBuffer(8), 1);

describe("RemoteSession", () => {
  it("opens with the model transferred, runs feeds and returns ORT tensors", async () => {
    const w = new FakeWorker(doubler);
    const s = await open(w);
    expect(w.sent[0].type).toBe("open");
    expect(w.transferred[0]).toHaveLength(1); // the model bytes move, not copied
    expect(s.wasmBytes).toBe(1 << 20);
    const x = new ort.Tensor("float32", Float32Array.of(1, 2, 3, 4), [2, 2]);
    const [a, b] = await Promise.all([s.run({ x }), s.run({ x })]); // two in flight, matched by id
    for (const out of [a, b]) {
      expect(out.y).toBeInstanceOf(ort.Tensor);
      expect(Array.from(out.y.data as Float32Array)).toEqual([2, 4, 6, 8]);
      expect(out.y.dims).toEqual([2, 2]);
    }
    expect(Array.from(x.data as Float32Array)).toEqual([1, 2, 3, 4]); // the caller's tensor is untouched
    expect(s.wasmBytes).toBe(2 << 20);
  });

  it("a session that cannot be created rejects open with the worker's message", async () => {
    const w = new FakeWorker((m) => (m.type === "open" ? { type: "error", id: null, message: "invalid protobuf" } : null));
    await expect(open(w)).rejects.toThrow("invalid protobuf");
    expect(w.terminated).toBe(true);
  });

  it("a failing run rejects that run only; a crashed worker rejects every run in flight", async () => {
    const s = await open(new FakeWorker(doubler));
    await expect(s.run({})).rejects.toThrow("input 'x' is missing");
    const x = new ort.Tensor("float32", Float32Array.of(1), [1]);
    expect(Array.from((await s.run({ x })).y.data as Float32Array)).toEqual([2]);

    const silent = new FakeWorker((m) => (m.type === "open" ? { type: "opened", wasmBytes: 0 } : null));
    const t = await open(silent);
    const pending = [t.run({ x }), t.run({ x })];
    silent.crash("out of memory");
    for (const p of pending) await expect(p).rejects.toThrow(/session worker stopped: out of memory/);
  });
});
