// Downloads the model files named in the manifest, with byte progress, checks each file's sha256
// and keeps verified files in the Cache API (keyed by path + sha256), so a second visit reads them
// from the browser cache and a re-exported model (new hash) is fetched again.
import type { FileEntry } from "./manifest";

export const CACHE_NAME = "attt2m-models-v1";

export class LoadError extends Error {
  override name = "LoadError";
  constructor(message: string, readonly hint: string) {
    super(message);
  }
}

export async function sha256Hex(buf: ArrayBuffer): Promise<string> {
  const d = new Uint8Array(await crypto.subtle.digest("SHA-256", buf));
  return Array.from(d, (b) => b.toString(16).padStart(2, "0")).join("");
}

export type Progress = (loadedBytes: number) => void;

function cacheKey(base: URL, f: FileEntry): string {
  return new URL(`${f.path}?sha256=${f.sha256}`, base).href;
}

async function openCache(): Promise<Cache | null> {
  try {
    return typeof caches === "undefined" ? null : await caches.open(CACHE_NAME);
  } catch {
    return null; // e.g. an insecure origin or a privacy mode: work without the cache
  }
}

async function download(url: string, f: FileEntry, signal: AbortSignal, onProgress: Progress): Promise<ArrayBuffer> {
  let res: Response;
  try {
    res = await fetch(url, { cache: "no-cache", signal });
  } catch (e) {
    throw new LoadError(`could not download ${f.path}: ${(e as Error).message}`, "Check that the server is still running (npm run demo) and reload.");
  }
  if (!res.ok) {
    throw new LoadError(
      `model file ${f.path} could not be downloaded (HTTP ${res.status})`,
      "The model files in public/models/ are missing or incomplete: re-run the ONNX export (`attt2m export --vq RUN --gpt RUN`, see docs/export.md), then rebuild with npm run demo.",
    );
  }
  if (!res.body) {
    const b = await res.arrayBuffer();
    onProgress(b.byteLength);
    return b;
  }
  const out = new Uint8Array(f.bytes);
  const reader = res.body.getReader();
  let n = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    if (n + value.byteLength > f.bytes) {
      throw new LoadError(
        `model file ${f.path} is larger than the ${f.bytes} bytes the manifest says`,
        "The file does not belong to this manifest: re-run the ONNX export so manifest.json and the files match.",
      );
    }
    out.set(value, n);
    n += value.byteLength;
    onProgress(n);
  }
  if (n !== f.bytes) {
    throw new LoadError(
      `model file ${f.path} has ${n} bytes, the manifest says ${f.bytes}`,
      "The download was cut off or the file does not match the manifest: reload, or re-run the ONNX export.",
    );
  }
  return out.buffer;
}

/** One model file, verified against its sha256; `fromCache` says where it came from. */
export async function loadFile(base: URL, f: FileEntry, signal: AbortSignal, onProgress: Progress): Promise<{ data: ArrayBuffer; fromCache: boolean }> {
  const cache = await openCache();
  const key = cacheKey(base, f);
  const hit = cache ? await cache.match(key) : undefined;
  if (hit) {
    const data = await hit.arrayBuffer();
    if ((await sha256Hex(data)) === f.sha256) {
      onProgress(f.bytes);
      return { data, fromCache: true };
    }
    await cache?.delete(key); // corrupt cache entry: fetch it again
  }
  const data = await download(new URL(f.path, base).href, f, signal, onProgress);
  const got = await sha256Hex(data);
  if (got !== f.sha256) {
    throw new LoadError(
      `model file ${f.path} failed its hash check (sha256 ${got.slice(0, 12)}…, manifest says ${f.sha256.slice(0, 12)}…)`,
      "The file is stale or corrupt: re-run the ONNX export so manifest.json and the files match, then reload.",
    );
  }
  // Not awaited: writing 24 MB to the Cache API is the browser's work, and the session for this
  // file can be created meanwhile (docs/bench.md, "What the app does for speed").
  cache
    ?.put(key, new Response(data.slice(0), { headers: { "content-type": "application/octet-stream" } }))
    .catch(() => undefined); // quota exceeded: the app still works, it just downloads again next time
  return { data, fromCache: false };
}

/** Drops cached files that the current manifest no longer names (an older export). */
export async function pruneCache(base: URL, keep: FileEntry[]): Promise<void> {
  const cache = await openCache();
  if (!cache) return;
  const wanted = new Set(keep.map((f) => cacheKey(base, f)));
  for (const req of await cache.keys()) if (!wanted.has(req.url)) await cache.delete(req);
}
