import { test, expect } from "@playwright/test";
import { readFileSync } from "node:fs";
import { generate, golden, openReady, watch } from "./helpers";

test("bad prompts give a clear message or a graceful motion, and run no script", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const status = page.getByTestId("status");
  for (const empty of ["", "   \n\t "]) {
    await page.getByTestId("prompt").fill(empty);
    await page.getByTestId("generate").click();
    await expect(status).toHaveAttribute("data-kind", "error");
    await expect(status).toContainText("Type a prompt first");
  }
  const long = "a person walks forward and then turns around ".repeat(45).slice(0, 2000);
  const r1 = await generate(page, long, 1);
  expect(r1.tokens.length).toBeGreaterThan(0);
  await expect(status).toContainText("cut to the first 62 word pieces");
  await expect(page.getByTestId("heatmap").locator("[data-word]")).toHaveCount(62);

  const r2 = await generate(page, "😀🕺💃", 2);
  expect(r2.tokens.length).toBeGreaterThan(0);
  await expect(status).toContainText("[UNK]");
  await expect(page.getByTestId("heatmap").locator("[data-word]")).toHaveCount(1);

  for (const xss of ["<img src=x onerror=alert(1)>", "<img src=x onerror=\"window.__pwned=1\"><script>window.__pwned=2</script>"]) {
    const r = await generate(page, xss, 3);
    expect(r.text).toBe(xss);
    expect(await page.locator("img").count()).toBe(0);
    expect(await page.locator("main script").count()).toBe(0);
    expect(await page.evaluate(() => (window as unknown as { __pwned?: number }).__pwned)).toBeUndefined();
  }
  // the swap view with a hostile prompt: captions are text too
  await page.getByTestId("prompt").fill("<b onmouseover=alert(1)>left</b>");
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("swap").click();
  await page.waitForFunction(() => window.__attt2m.last !== null);
  expect(await page.locator("b").count()).toBe(0);
  expect(w.errors).toEqual([]);
});

test("a bad seed is refused with a message", async ({ page }) => {
  await openReady(page);
  await page.getByTestId("prompt").fill("a person jumps");
  await page.getByTestId("seed").fill("");
  await page.getByTestId("generate").click();
  await expect(page.getByTestId("status")).toContainText("not a whole number");
});

test("a missing model file shows the error state, naming the file and the fix", async ({ page }) => {
  const w = watch(page);
  await page.route("**/models/generator_step.onnx", (r) => r.fulfill({ status: 404, body: "not found" }));
  await page.goto("/");
  const status = page.getByTestId("status");
  await expect(status).toHaveAttribute("data-kind", "error");
  await expect(status).toContainText("generator_step.onnx");
  await expect(status).toContainText("HTTP 404");
  await expect(status).toContainText("re-run the ONNX export");
  await expect(page.getByTestId("stage-msg")).toContainText("generator_step.onnx");
  await expect(page.getByTestId("generate")).toBeDisabled();
  await page.waitForTimeout(500); // later progress from the other files must not overwrite it
  await expect(status).toHaveAttribute("data-kind", "error");
  expect(w.errors).toEqual([]);
});

test("a corrupted model file fails its hash check", async ({ page }) => {
  await page.route("**/models/vq_decoder.onnx", async (r) => {
    const res = await r.fetch();
    const body = Buffer.from(await res.body());
    body[body.length - 1] ^= 0xff;
    await r.fulfill({ status: 200, body, headers: { "content-type": "application/octet-stream" } });
  });
  await page.goto("/");
  await expect(page.getByTestId("status")).toContainText("vq_decoder.onnx failed its hash check");
});

test("a corrupted weights file of a prepared graph fails its hash check, named", async ({ page }) => {
  const manifest = (await (await page.request.get("/models/manifest.json")).json()) as { files: Record<string, { weights?: { path: string } }> };
  test.skip(!manifest.files.text_encoder.weights, "the model's graphs are not prepared");
  await page.route(`**/models/${manifest.files.text_encoder.weights!.path}`, async (r) => {
    const res = await r.fetch();
    const body = Buffer.from(await res.body());
    body[0] ^= 0xff;
    await r.fulfill({ status: 200, body, headers: { "content-type": "application/octet-stream" } });
  });
  await page.goto("/");
  await expect(page.getByTestId("status")).toContainText("text_encoder.weights failed its hash check");
  await expect(page.getByTestId("generate")).toBeDisabled();
});

test("a missing manifest says that no model is exported", async ({ page }) => {
  await page.route("**/models/manifest.json", (r) => r.fulfill({ status: 404, body: "" }));
  await page.goto("/");
  await expect(page.getByTestId("status")).toContainText("manifest.json could not be loaded (HTTP 404)");
});

test("a manifest with a bad field names the field", async ({ page }) => {
  await page.route("**/models/manifest.json", async (r) => {
    const m = await (await r.fetch()).json();
    m.skeleton.parents = m.skeleton.parents.slice(1);
    await r.fulfill({ status: 200, json: m });
  });
  await page.goto("/");
  await expect(page.getByTestId("status")).toContainText('"skeleton.parents"');
});

test("no WebAssembly: the page says so", async ({ page }) => {
  await page.addInitScript(() => {
    // @ts-expect-error simulate a browser without WebAssembly
    delete globalThis.WebAssembly;
  });
  await page.goto("/");
  await expect(page.getByTestId("status")).toContainText("WebAssembly");
  await expect(page.getByTestId("status")).toHaveAttribute("data-kind", "error");
});

test("no WebGL: a message in the player's place; generating, the heatmap, compare and downloads still work", async ({ page }) => {
  const w = watch(page);
  await page.addInitScript(() => {
    // a browser that gives the page no WebGL context (WebGL off or blocked)
    const get = HTMLCanvasElement.prototype.getContext;
    HTMLCanvasElement.prototype.getContext = function (this: HTMLCanvasElement, kind: string, ...rest: unknown[]) {
      return /webgl/i.test(kind) ? null : (get as (...a: unknown[]) => unknown).call(this, kind, ...rest);
    } as typeof HTMLCanvasElement.prototype.getContext;
  });
  await openReady(page);
  const msg = page.getByTestId("stage-msg");
  await expect(msg).toBeVisible();
  await expect(msg).toHaveAttribute("data-kind", "error");
  await expect(msg).toContainText("needs WebGL");
  const g = (await golden(page)).cases[0];
  const r = await generate(page, g.text, g.seed);
  expect(r.tokens).toEqual(g.tokens); // the same motion as with a player
  await expect(msg).toContainText("needs WebGL"); // still in the player's place after the motion
  await expect(page.getByTestId("heatmap").locator("[data-word]").first()).toBeVisible();
  const [dj] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-json").click()]);
  expect(JSON.parse(readFileSync((await dj.path())!, "utf8")).tokens).toEqual(g.tokens);
  // the compare view: both motions, a note in each player's place
  await page.getByTestId("prompt").fill("a person waves with the left hand");
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("swap").click();
  await page.waitForFunction(() => window.__attt2m.last !== null && window.__attt2m.results.length === 2);
  const compare = page.getByTestId("compare");
  await expect(compare.locator(".compare-cell")).toHaveCount(2);
  await expect(compare.locator("canvas")).toHaveCount(0);
  await expect(compare.locator(".compare-cell", { hasText: "No WebGL" })).toHaveCount(2);
  expect(w.errors).toEqual([]);
});

test("second visit loads the model from the browser cache", async ({ page }) => {
  await openReady(page);
  expect(await page.evaluate(() => window.__attt2m.fromCache)).toBe(false);
  // every file but golden.json is cached, the prefill graph too (it loads after "ready"), and each prepared graph's weights file
  const kept = await page.evaluate(() => Object.entries(window.__attt2m.manifest!.files as Record<string, { weights?: unknown }>).filter(([k]) => k !== "golden").reduce((n, [, e]) => n + (e.weights ? 2 : 1), 0));
  await expect.poll(() => page.evaluate(async () => (await (await caches.open("attt2m-models-v1")).keys()).length)).toBe(kept);
  await page.evaluate(async () => {
    const c = await caches.open("attt2m-models-v1");
    await c.put(new URL("models/old.onnx?sha256=" + "0".repeat(64), location.href).href, new Response("stale"));
  });
  const onnx: string[] = [];
  page.on("request", (r) => /\.(onnx|weights)$/.test(r.url()) && onnx.push(r.url()));
  await page.reload();
  await page.waitForFunction(() => window.__attt2m?.ready === true);
  expect(await page.evaluate(() => window.__attt2m.fromCache)).toBe(true);
  expect(onnx, "model files were downloaded again").toEqual([]);
  await expect(page.getByTestId("status")).toContainText("from the browser cache");
  // files of an older export are dropped from the cache
  await expect.poll(() => page.evaluate(async () => (await (await caches.open("attt2m-models-v1")).keys()).map((r) => r.url).filter((u) => u.includes("old.onnx")))).toEqual([]);
  expect(await page.evaluate(async () => (await (await caches.open("attt2m-models-v1")).keys()).length)).toBe(kept);
});

test("the demo server sends the model graphs and ORT's .wasm as they are, not gzipped on the fly", async ({ page, request }) => {
  // vite preview compressed them per request: ~1.6 s of a first visit on 2 cores (docs/bench.md)
  const wasm: string[] = [];
  page.on("request", (r) => r.url().endsWith(".wasm") && wasm.push(r.url()));
  await openReady(page);
  const manifest = await page.evaluate(() => window.__attt2m.manifest as { files: Record<string, { path: string; bytes: number }>; residual: unknown });
  const graphs = Object.values(manifest.files).filter((f) => f.path.endsWith(".onnx"));
  const weights = Object.values(manifest.files as Record<string, { weights?: { path: string; bytes: number } }>).flatMap((f) => (f.weights ? [f.weights] : [])); // prepared graphs' weights files
  expect(graphs.length).toBe((manifest.residual ? 5 : 4) + ("generator_prefill" in manifest.files ? 1 : 0)); // text encoder, word_kv, step, decoder (+ residual_step, + generator_prefill)
  expect(wasm.length).toBe(1);
  for (const [url, bytes] of [...[...graphs, ...weights].map((f) => [`models/${f.path}`, f.bytes] as const), [wasm[0], null] as const]) {
    const res = await request.get(url, { headers: { "Accept-Encoding": "gzip, deflate, br, zstd" } });
    expect(res.ok(), url).toBe(true);
    expect(res.headers()["content-encoding"], url).toBeUndefined();
    if (bytes !== null) expect((await res.body()).byteLength, url).toBe(bytes);
  }
  // the rest (HTML, JS, JSON) is still compressed
  const manifestRes = await request.get("models/manifest.json", { headers: { "Accept-Encoding": "gzip" } });
  expect(manifestRes.headers()["content-encoding"]).toBe("gzip");
});

test("Content-Security-Policy: no inline script, no eval; the app works under it", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const csp = await page.locator('meta[http-equiv="Content-Security-Policy"]').getAttribute("content");
  expect(csp).toContain("script-src 'self' 'wasm-unsafe-eval'");
  expect(csp).not.toContain("unsafe-inline");
  expect(csp).not.toMatch(/'unsafe-eval'/);
  const violations: string[] = [];
  await page.exposeFunction("__violation", (d: string) => violations.push(d));
  await page.evaluate(() => {
    document.addEventListener("securitypolicyviolation", (e) => (window as unknown as { __violation: (d: string) => void }).__violation(e.violatedDirective));
    const s = document.createElement("script");
    s.textContent = "window.__inline = 1";
    document.body.append(s);
    // a string handed to setTimeout is compiled by the page itself: eval-like, so blocked
    (setTimeout as unknown as (code: string, ms: number) => void)("window.__evaled = 1", 0);
  });
  await page.waitForTimeout(300);
  const ran = await page.evaluate(() => [(window as unknown as { __inline?: number }).__inline, (window as unknown as { __evaled?: number }).__evaled]);
  expect(ran).toEqual([undefined, undefined]);
  expect(violations.length).toBeGreaterThanOrEqual(2);
  expect(violations.every((d) => d.startsWith("script-src"))).toBe(true);
  await generate(page, "a person jumps", 0); // WebAssembly inference runs under the policy
  expect(w.errors).toEqual([]);
});
