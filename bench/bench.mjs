// `npm run bench`: times the production build in headless Chromium against Python onnxruntime
// (same graphs) and the PyTorch sampler, for a fixed-length 196-frame motion (49 codes). The PyTorch
// row needs the training runs (not in git): on a clone without them it is not timed, and says so.
// Writes bench/results.json and the table between the markers in docs/bench.md (docs/bench.md).
//
// env: BENCH_PUBLIC_DIR  folder holding models/ (default public/), served through ATTT2M_PUBLIC_DIR
//      BENCH_CKPT        folder with the torch runs gpt/ and vq/ (default runs/shipped)
//      BENCH_PROMPTS     prompts timed per thread count (default 20), BENCH_MEMORY_RUNS (default 200)
//      BENCH_PORT        preview port (default 4175), CHROMIUM_PATH (default /usr/bin/chromium)
//      BENCH_SETTLE_MS   wait after starting a browser before opening the app (default 4000)
//      BENCH_ONLY=player only the player's frame times (body / skeleton / both), merged into
//                        bench/results.json and their block in docs/bench.md; BENCH_FRAME_MS ms of
//                        playback per round and view (default 1500)
//      BENCH_ONLY=timeline only the timeline of prompts: BENCH_TIMELINES timelines (default 10) of
//                        three 4 s segments against single 4 s motions, merged into results.json's
//                        "timeline" and its block in docs/bench.md (also part of a full run)
import { chromium } from "@playwright/test";
import { untilStill } from "./still.mjs";
import { newProfile, settle } from "./profile.mjs";
import { spawn, execFileSync } from "node:child_process";
import { readFileSync, writeFileSync, existsSync } from "node:fs";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..");
const env = process.env;
const publicDir = path.resolve(root, env.BENCH_PUBLIC_DIR ?? "public");
const ckpt = path.resolve(root, env.BENCH_CKPT ?? "runs/shipped");
const nPrompts = Number(env.BENCH_PROMPTS ?? 20);
const memoryRuns = Number(env.BENCH_MEMORY_RUNS ?? 200);
const port = Number(env.BENCH_PORT ?? 4175);
const CODES = 49; // 196 frames; the length select's "9.8 s (max)" at 20 fps
const WARMUP = 2;
// the first motion of a first visit is asked for this long after the model is ready (a person typing)
const FIRST_WAIT_MS = Number(env.BENCH_FIRST_WAIT_MS ?? 1500);
const SEED = 0;
const BASE_PROMPTS = [
  "a person walks forward and waves with the left hand",
  "a person runs in a circle clockwise",
  "a person jumps up and down",
  "a person walks backward slowly",
  "a man kicks with the right leg",
  "someone sits down on a chair and stands up again",
  "a person throws a ball with the right hand",
  "a person turns around and walks away",
  "a person crouches and then jumps forward",
  "the person raises both arms above the head",
  "a man walks up the stairs",
  "a person dances happily",
  "a person stumbles and almost falls",
  "someone waves with both hands",
  "a person walks in a zigzag",
  "a person does jumping jacks",
  "a person picks something up from the floor",
  "a person punches forward with the left fist",
  "a person walks slowly while looking around",
  "a person runs forward then stops suddenly",
];
const playerOnly = env.BENCH_ONLY === "player";
const timelineOnly = env.BENCH_ONLY === "timeline";
if (env.BENCH_ONLY && !playerOnly && !timelineOnly) {
  console.error(`bench: BENCH_ONLY=${env.BENCH_ONLY}: the parts are "player" and "timeline"`);
  process.exit(2);
}
const TL_ROUNDS = Number(env.BENCH_TIMELINES ?? 10);
const TL_SEGMENTS = 3;
const TL_SECONDS = "4"; // each segment 20 codes; after the first, a 12-code prefix (docs/contract.md "Timeline")
const FRAME_MS = Number(env.BENCH_FRAME_MS ?? 1500); // playback timed per round and view
const FRAME_ROUNDS = 6; // the views interleaved, round by round (a shared machine's load hits each alike)
const SHOWS = ["body", "skeleton", "both"];
const loadAtStart = os.loadavg()[0];
const prompts = Array.from({ length: nPrompts }, (_, k) => BASE_PROMPTS[k % BASE_PROMPTS.length]);

const die = (msg) => {
  console.error(`bench: ${msg}`);
  process.exit(2);
};
if (!existsSync(path.join(publicDir, "models", "manifest.json"))) die(`${publicDir}/models/manifest.json not found (set BENCH_PUBLIC_DIR or run the export)`);
const manifest = JSON.parse(readFileSync(path.join(publicDir, "models", "manifest.json"), "utf8"));
if (manifest.generator.max_codes < CODES) die(`the model's max_codes is ${manifest.generator.max_codes}, the bench needs ${CODES}`);
// why py_bench.py leaves out the PyTorch row: a model with residual codes (it times the base codes alone), or no runs
const torchSkipped = manifest.residual ? "the model decodes residual codes, which the PyTorch row does not" : "the training runs are not in this clone (BENCH_CKPT)";

const pct = (xs) => {
  const s = [...xs].sort((a, b) => a - b);
  const at = (q) => {
    const i = (s.length - 1) * q; // numpy's default (linear) percentile
    const lo = Math.floor(i);
    return s[lo] + (s[Math.min(lo + 1, s.length - 1)] - s[lo]) * (i - lo);
  };
  return { p50: at(0.5), p95: at(0.95) };
};
const r1 = (x) => Math.round(x * 10) / 10;

// ---------- Python: onnxruntime on the same graphs, and the PyTorch sampler ----------
let python;
if (!playerOnly && !timelineOnly) {
  console.log(`bench: Python onnxruntime${existsSync(path.join(ckpt, "gpt", "ckpt.pt")) && !manifest.residual ? " + PyTorch" : ` (no PyTorch row: ${manifest.residual ? "residual codes" : `${path.relative(root, ckpt) || ckpt}/gpt/ckpt.pt not found`})`} (${nPrompts} prompts, ${CODES} codes, 1 thread)…`);
  const py = path.join(root, ".venv/bin/python");
  try {
    const out = execFileSync(py, [path.join(root, "bench/py_bench.py"), "--models", path.join(publicDir, "models"), "--ckpt", ckpt, "--codes", String(CODES), "--prompts-json", JSON.stringify(prompts), "--seed", String(SEED), "--warmup", String(WARMUP)], {
      cwd: root,
      env: { ...env, HF_HUB_OFFLINE: "1", OMP_NUM_THREADS: "1" },
      stdio: ["ignore", "pipe", "inherit"],
    });
    python = JSON.parse(out.toString().trim().split("\n").pop());
  } catch (e) {
    die(`bench/py_bench.py failed (${e.status ?? e.message})`);
  }
}

// ---------- the production build, served by vite preview ----------
const vite = path.join(root, "node_modules/vite/bin/vite.js");
const viteEnv = { ...env, ATTT2M_PUBLIC_DIR: publicDir };
console.log(`bench: vite build (models from ${publicDir}/models)…`);
// a private build folder: web/dist may be served by an e2e run at the same time
const outDir = path.join(os.tmpdir(), `attt2m-bench-dist-${process.pid}`);
execFileSync("node", [vite, "build", "--config", "web/vite.config.ts", "--logLevel", "warn", "--outDir", outDir], { cwd: root, env: viteEnv, stdio: "inherit" });
const server = spawn("node", [vite, "preview", "--config", "web/vite.config.ts", "--outDir", outDir, "--port", String(port), "--strictPort", "--bypass-lock"], { cwd: root, env: viteEnv, stdio: ["ignore", "pipe", "inherit"] });
const stopServer = () => server.kill("SIGTERM");
process.on("exit", stopServer);
const base = `http://localhost:${port}`;
for (let t = 0; ; t++) {
  try {
    if ((await fetch(base)).ok) break;
  } catch {
    /* not up yet */
  }
  if (t > 300) die(`vite preview did not answer on ${base}`);
  await new Promise((r) => setTimeout(r, 100));
}

const launchOptions = {
  executablePath: env.CHROMIUM_PATH ?? "/usr/bin/chromium",
  headless: true,
  // the e2e flags (e2e/playwright.config.ts), plus gc() and an immediate measureUserAgentSpecificMemory for the memory readings
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run", "--js-flags=--expose-gc", "--enable-blink-features=ForceEagerMeasureMemory"],
};
const viewport = { width: 1280, height: 800 };
// Each thread count runs in a browser profile of its own, new, empty and on disk (bench/profile.mjs:
// a return visit then finds ORT's compiled WASM in Chrome's code cache, which an incognito context
// does not keep; both are timed), opened SETTLE_MS after that browser starts.
const SETTLE_MS = Number(env.BENCH_SETTLE_MS ?? 4000);
const browser = await chromium.launch(launchOptions); // the incognito return visit
const chromiumVersion = browser.version();

/** Opens the app in a new tab of the context; ms until it is interactive (model ready). */
async function open(context, threads) {
  const page = await context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  const t0 = Date.now();
  await page.goto(`${base}/?threads=${threads}`);
  await page.waitForFunction(() => window.__attt2m?.ready === true || window.__attt2m?.error !== null, null, { timeout: 120_000, polling: 10 });
  const interactiveMs = Date.now() - t0;
  const err = await page.evaluate(() => window.__attt2m.error);
  if (err) die(`the app failed to load: ${err}`);
  await page.selectOption('[data-testid="length"]', "9.8");
  const info = await page.evaluate(() => ({ loadMs: window.__attt2m.loadMs, filesMs: window.__attt2m.filesMs, isolated: crossOriginIsolated, domMs: performance.getEntriesByType("navigation")[0].domContentLoadedEventEnd }));
  return { page, errors, interactiveMs, ...info };
}

let notStill = 0; // generations started while the page still redrew (after 3 s of waiting)
/** Before a timed generation: the previous motion paused, the page still (unless waitStill is
 * false), the prompt and seed typed. */
async function prepare(page, prompt, seed, waitStill) {
  await page.evaluate(() => {
    window.__attt2m.last = null;
    const play = document.querySelector('[data-testid="play"]');
    if (play?.getAttribute("aria-label") === "Pause") play.click();
  });
  if (waitStill && !(await untilStill(page)).still) notStill++;
  await page.fill('[data-testid="prompt"]', prompt);
  await page.fill('[data-testid="seed"]', String(seed));
}

/** One generation with the page otherwise idle: the previous motion's playback is paused and the
 * players have stopped redrawing (bench/still.mjs; headless Chromium renders with SwiftShader on
 * the same 2 cores; docs/bench.md). */
async function generate(page, prompt, seed, waitStill = true) {
  await prepare(page, prompt, seed, waitStill);
  await page.click('[data-testid="generate"]');
  await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000, polling: 10 });
  const last = await page.evaluate(() => {
    const l = window.__attt2m.last;
    return l && { tokens: l.tokens.length, frames: l.joints.length, timings: l.timings };
  });
  if (!last) die(`generation failed for ${JSON.stringify(prompt)}: ${await page.textContent('[data-testid="status"]')}`);
  if (last.tokens !== CODES || last.frames !== 4 * CODES) die(`${JSON.stringify(prompt)} gave ${last.tokens} codes / ${last.frames} frames, expected ${CODES} / ${4 * CODES}`);
  return last.timings;
}

/** The samples view: one prompt, seeds seed..seed+3 as one batch. -> ms from the click until the
 * four motions are in, and the worker's code generation time for the batch. */
async function generateSamples(page, prompt, seed) {
  await prepare(page, prompt, seed, true);
  const t0 = await page.evaluate(() => performance.now());
  await page.click('[data-testid="generate"]');
  await page.waitForFunction(() => window.__attt2m.last !== null && window.__attt2m.results.length === 4, null, { timeout: 120_000, polling: 10 });
  const r = await page.evaluate((t) => ({ ms: performance.now() - t, seeds: window.__attt2m.results.map((m) => m.seed), tokens: window.__attt2m.results.map((m) => m.tokens.length), generate: window.__attt2m.last.timings.generate_ms }), t0);
  if (r.tokens.some((n) => n !== CODES)) die(`samples of ${JSON.stringify(prompt)} gave ${r.tokens} codes, expected ${CODES} each`);
  return r;
}

/** After GC: the page's JS heap (CDP), the worker's JS + WASM memory (measureUserAgentSpecificMemory,
 * needs crossOriginIsolated) and ORT's WASM memory as the worker reports it. */
async function memory(page, cdp) {
  const worker = page.workers()[0];
  await page.evaluate(() => globalThis.gc?.());
  await worker?.evaluate(() => globalThis.gc?.());
  await cdp.send("HeapProfiler.collectGarbage");
  const { usedSize } = await cdp.send("Runtime.getHeapUsage");
  const workerTotal = await page.evaluate(async () => {
    const r = await performance.measureUserAgentSpecificMemory();
    return r.breakdown.filter((b) => b.attribution.some((a) => a.scope === "DedicatedWorkerGlobalScope")).reduce((s, b) => s + b.bytes, 0);
  });
  const wasm = await page.evaluate(() => window.__attt2m.wasmBytes);
  return { page_js_heap_bytes: usedSize, worker_total_bytes: workerTotal, worker_js_heap_bytes: workerTotal - wasm, wasm_bytes: wasm };
}

const pause = (page) =>
  page.evaluate(() => {
    const play = document.querySelector('[data-testid="play"]');
    if (play?.getAttribute("aria-label") === "Pause") play.click();
  });

/** The player's frame time while a motion plays (the app's own requestAnimationFrame loop: setFrame
 * + render of every player on screen): for each view (body, skeleton, both) in turn, FRAME_ROUNDS
 * rounds of FRAME_MS, after a warm-up round not counted. -> {view: {p50, p95}} over the rounds, in ms
 * per drawn frame (every player drawn once), and the players drawn. */
async function frameTimes(page) {
  const t = Object.fromEntries(SHOWS.map((v) => [v, []]));
  await page.evaluate(() => {
    const play = document.querySelector('[data-testid="play"]');
    if (play?.getAttribute("aria-label") === "Play") play.click();
  });
  let players = 0;
  for (let r = 0; r <= FRAME_ROUNDS; r++)
    for (const v of SHOWS) {
      await page.selectOption('[data-testid="show"]', v);
      await page.waitForTimeout(300); // this view's shaders compiled, its first frames drawn
      const m = await page.evaluate(async (ms) => {
        const players = [...document.querySelectorAll("canvas[data-show]")].filter((c) => c.offsetParent !== null).length; // the players on screen
        const a = window.__attt2m.renders();
        const t0 = performance.now();
        await new Promise((ok) => setTimeout(ok, ms));
        return { ms: performance.now() - t0, renders: window.__attt2m.renders() - a, players };
      }, FRAME_MS);
      players = m.players;
      if (r > 0) t[v].push(m.ms / (m.renders / m.players));
    }
  await pause(page);
  return { players, ms_per_frame: Object.fromEntries(SHOWS.map((v) => [v, pct(t[v])])) };
}

/** Frame times with one player (the Generate view) and with four (the samples view), each timed
 * from a still page, its 196-frame motion(s) playing. */
async function playerBench() {
  console.log(`bench: player frame times (${FRAME_ROUNDS} rounds of ${FRAME_MS} ms of playback per view)…`);
  const context = await browser.newContext({ viewport });
  const { page, errors } = await open(context, 1);
  await generate(page, BASE_PROMPTS[0], SEED);
  await pause(page);
  await untilStill(page);
  const canvas = await page.evaluate(() => {
    const c = document.querySelector('[data-testid="player"]');
    return [c.width, c.height];
  });
  const one = await frameTimes(page);
  await page.click('[data-testid="tab-samples"]');
  await generateSamples(page, BASE_PROMPTS[0], SEED);
  await pause(page);
  await untilStill(page);
  const cells = await page.evaluate(() => [...document.querySelectorAll('[data-testid^="sample-player-"]')].map((c) => [c.width, c.height]));
  const four = await frameTimes(page);
  await page.selectOption('[data-testid="show"]', "body");
  if (errors.length) die(`page errors: ${errors.join(" | ")}`);
  await context.close();
  return { playback_ms_per_round: FRAME_MS, rounds: FRAME_ROUNDS, one_player: { canvas_px: canvas, players: one.players, ms_per_frame: one.ms_per_frame }, four_players: { canvas_px: cells, players: four.players, ms_per_frame: four.ms_per_frame } };
}

const playerText = (r, when) => {
  const cell = (x) => `${r1(x.p50)} / ${r1(x.p95)}`;
  const row = (name, p) => `| ${name} | ${SHOWS.map((v) => cell(p.ms_per_frame[v])).join(" | ")} |`;
  return [
    `Player frame time while a 196-frame motion plays, ms per drawn frame (every player on screen drawn once; p50 / p95 over ${r.rounds} rounds of ${r.playback_ms_per_round / 1000} s per view, the views interleaved round by round): ${when}.`,
    "",
    `| players on screen | ${SHOWS.join(" | ")} |`,
    "|---|---|---|---|",
    row(`one (Generate view, ${r.one_player.canvas_px.join(" × ")} px)`, r.one_player),
    row(`four (Samples view, ${r.four_players.canvas_px[0]?.join(" × ") ?? "?"} px each)`, r.four_players),
  ].join("\n");
};

const writeBlock = (name, text) => {
  const docs = path.join(root, "docs/bench.md");
  if (!existsSync(docs)) return false;
  const s = readFileSync(docs, "utf8");
  const a = s.indexOf(`<!-- ${name}:start -->`);
  const z = s.indexOf(`<!-- ${name}:end -->`);
  if (a < 0 || z < a) return false;
  writeFileSync(docs, `${s.slice(0, a)}<!-- ${name}:start -->\n${text}\n${s.slice(z)}`);
  return true;
};

const hostLine = () => `${os.cpus().length} × ${os.cpus()[0]?.model ?? "CPU"}, Chromium ${chromiumVersion}, ${new Date().toISOString().slice(0, 16)} UTC, 1-min load average ${loadAtStart.toFixed(2)} at the start, ${os.loadavg()[0].toFixed(2)} at the end`;

/**
 * The timeline of prompts (issue #25 item 4): TL_ROUNDS timelines of TL_SEGMENTS segments of
 * TL_SECONDS s each through the Timeline view, against single motions of that length through the
 * Generate view (the same prompts, from a still page). Per segment: the worker's time (encoding +
 * code generation with the prefix's prefill + decoding with its context, the splice and the whole
 * motion's joints); and whether each next segment was in before playback (started with the first
 * segment) reached the frames it rewrites (its start - 24) and before the segment playing ended.
 */
async function timelineBench() {
  console.log(`bench: timeline, ${TL_ROUNDS} timelines of ${TL_SEGMENTS} × ${TL_SECONDS} s against single ${TL_SECONDS} s motions…`);
  const context = await browser.newContext({ viewport });
  const { page, errors } = await open(context, 1);
  const fps = manifest.skeleton.fps;
  const promptOf = (r, k) => BASE_PROMPTS[(TL_SEGMENTS * r + k) % BASE_PROMPTS.length];
  await page.selectOption('[data-testid="length"]', TL_SECONDS);
  const single = [], phase = { single: { encode: [], generate: [], decode: [] }, first: { encode: [], generate: [], decode: [] }, continued: { encode: [], generate: [], decode: [] } };
  const add = (to, t) => (to.encode.push(t.encode_ms), to.generate.push(t.generate_ms), to.decode.push(t.decode_ms));
  for (let r = 0; r < WARMUP + TL_ROUNDS; r++) {
    for (let k = 0; k < TL_SEGMENTS; k++) {
      await prepare(page, promptOf(r, k), SEED + k, true);
      await page.click('[data-testid="generate"]');
      await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000, polling: 10 });
      const t = await page.evaluate(() => window.__attt2m.last?.timings);
      if (!t) die(`a single ${TL_SECONDS} s motion failed: ${await page.textContent('[data-testid="status"]')}`);
      if (r >= WARMUP) single.push(t.encode_ms + t.generate_ms + t.decode_ms);
      if (r >= WARMUP) add(phase.single, t);
    }
  }
  await page.click('[data-testid="tab-timeline"]');
  const first = [], continued = [], prefill = [], beforeRewrite = [], beforeEnd = [];
  let waited = 0;
  for (let r = 0; r < WARMUP + TL_ROUNDS; r++) {
    await page.evaluate(() => {
      window.__attt2m.last = null;
      const play = document.querySelector('[data-testid="play"]');
      if (play?.getAttribute("aria-label") === "Pause") play.click();
    });
    await untilStill(page);
    while ((await page.locator('[data-testid="segment"]').count()) < TL_SEGMENTS) await page.click('[data-testid="segment-add"]');
    for (let k = 0; k < TL_SEGMENTS; k++) {
      await page.locator('[data-testid="segment-text"]').nth(k).fill(promptOf(r, k));
      await page.locator('[data-testid="segment-seconds"]').nth(k).fill(TL_SECONDS);
    }
    await page.fill('[data-testid="seed"]', String(SEED));
    await page.click('[data-testid="generate"]');
    await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000, polling: 10 });
    const got = await page.evaluate(() => ({ last: window.__attt2m.last, arrivals: window.__attt2m.arrivals }));
    if (!got.last?.segments) die(`a timeline failed: ${await page.textContent('[data-testid="status"]')}`);
    if (r < WARMUP) continue;
    const segs = got.last.segments;
    const a0 = got.arrivals[0].ms; // playback starts here
    segs.forEach((sg, k) => {
      const ms = sg.timings.encode_ms + sg.timings.generate_ms + sg.timings.decode_ms;
      (k === 0 ? first : continued).push(ms);
      add(k === 0 ? phase.first : phase.continued, sg.timings);
      if (k === 0) return;
      prefill.push(sg.prefix);
      const at = got.arrivals[k].ms;
      beforeRewrite.push(a0 + (Math.max(0, sg.start_frame - 24) / fps) * 1000 - at); // > 0: in before playback reached what it rewrites
      beforeEnd.push(a0 + (sg.start_frame / fps) * 1000 - at); // > 0: in before the segment playing ended
      if (beforeRewrite[beforeRewrite.length - 1] < 0) waited++; // playback got there first and waited (Timeline.hold)
    });
  }
  if (errors.length) die(`page errors: ${errors.join(" | ")}`);
  await context.close();
  const min = (xs) => Math.min(...xs);
  return {
    rounds: TL_ROUNDS, segments: TL_SEGMENTS, seconds: Number(TL_SECONDS), prefix_codes: [...new Set(prefill)],
    single_ms: pct(single), first_segment_ms: pct(first), continued_segment_ms: pct(continued),
    phases_p50_ms: Object.fromEntries(Object.entries(phase).map(([k, v]) => [k, Object.fromEntries(Object.entries(v).map(([q, xs]) => [q, pct(xs).p50]))])),
    continued_over_single: pct(continued).p50 / pct(single).p50,
    margin_before_rewritten_ms: { min: min(beforeRewrite), ...pct(beforeRewrite) }, margin_before_end_ms: { min: min(beforeEnd), ...pct(beforeEnd) }, waits: waited,
  };
}

const timelineText = (r, when) => [
  `Timeline of prompts (the Timeline view, 1 thread): ${r.rounds} timelines of ${r.segments} segments of ${r.seconds} s (${r.seconds * manifest.skeleton.fps / 4} codes; after the first, a prefix of ${r.prefix_codes.join(", ")} codes), against single ${r.seconds} s motions of the same prompts; p50 / p95 in ms; ${when}.`,
  "",
  "| what | worker time per motion or segment | encoding / code generation / decoding, p50 |",
  "|---|---|---|",
  `| single ${r.seconds} s motion (Generate view) | ${r1(r.single_ms.p50)} / ${r1(r.single_ms.p95)} | ${["encode", "generate", "decode"].map((q) => r1(r.phases_p50_ms.single[q])).join(" / ")} |`,
  `| timeline, segment 1 | ${r1(r.first_segment_ms.p50)} / ${r1(r.first_segment_ms.p95)} | ${["encode", "generate", "decode"].map((q) => r1(r.phases_p50_ms.first[q])).join(" / ")} |`,
  `| timeline, segments 2-${r.segments} (prefill + codes, decode with context + the whole motion's joints) | ${r1(r.continued_segment_ms.p50)} / ${r1(r.continued_segment_ms.p95)} | ${["encode", "generate", "decode"].map((q) => r1(r.phases_p50_ms.continued[q])).join(" / ")} |`,
  "",
  `A continued segment costs **${r.continued_over_single.toFixed(2)}x** a single motion of its length (p50). Each next segment was in ${r1(r.margin_before_rewritten_ms.p50)} ms (p50; least ${r1(r.margin_before_rewritten_ms.min)} ms) before playback, started with the first segment, reached the 24 frames it rewrites, and ${r1(r.margin_before_end_ms.p50)} ms (least ${r1(r.margin_before_end_ms.min)} ms) before the segment playing ended; playback waited ${r.waits} times.`,
].join("\n");

/** BENCH_ONLY=KEY: one block alone; writes bench/results.json's KEY (with the host) and its block in docs/bench.md, then exits. */
const benchOnly = async (key, run, textOf, block, machine = {}) => {
  const result = await run();
  await browser.close();
  stopServer();
  const file = path.join(root, "bench/results.json");
  const old = existsSync(file) ? JSON.parse(readFileSync(file, "utf8")) : {};
  const host = { cpus: os.cpus().length, cpu_model: os.cpus()[0]?.model ?? "unknown", chromium: chromiumVersion, date: new Date().toISOString(), ...machine, loadavg_1m_at_start: loadAtStart, loadavg_1m_at_end: os.loadavg()[0] };
  writeFileSync(file, JSON.stringify({ ...old, [key]: { ...result, machine: host } }, null, 2) + "\n");
  const text = textOf(result, hostLine());
  console.log("\n" + text + "\n");
  console.log(`bench: wrote bench/results.json's "${key}"${writeBlock(block, text) ? " and its block in docs/bench.md" : ""}`);
  process.exit(0);
};

if (timelineOnly) await benchOnly("timeline", timelineBench, timelineText, "bench-timeline", { model_version: manifest.model_version });
if (playerOnly) await benchOnly("player", playerBench, playerText, "bench-player");

const browserResults = {};
let memoryResult = null;
let cachedInteractiveMs = null;
for (const threads of [1, 2]) {
  const profile = await newProfile({ ...launchOptions, viewport }, SETTLE_MS);
  const context = profile.context;
  const { page, errors, interactiveMs, loadMs, filesMs, domMs, isolated } = await open(context, threads);
  console.log(`bench: browser, ${threads} thread(s): page usable after ${r1(domMs)} ms, model ready after ${interactiveMs} ms (worker: files ${r1(filesMs)} ms + sessions ${r1(loadMs - filesMs)} ms), crossOriginIsolated=${isolated}`);
  if (threads > 1 && !isolated) die("the page is not crossOriginIsolated, so ORT cannot use threads (check COOP/COEP on the preview server)");
  const t = { encode: [], generate: [], decode: [], total: [] };
  let firstMs = null; // the first motion of the visit (the first warm-up), worker time
  await settle(FIRST_WAIT_MS);
  for (let k = 0; k < WARMUP + prompts.length; k++) {
    const p = k < WARMUP ? prompts[k] : prompts[k - WARMUP];
    const m = await generate(page, p, SEED);
    if (k === 0) firstMs = m.encode_ms + m.generate_ms + m.decode_ms;
    if (k < WARMUP) continue;
    t.encode.push(m.encode_ms);
    t.generate.push(m.generate_ms);
    t.decode.push(m.decode_ms);
    t.total.push(m.encode_ms + m.generate_ms + m.decode_ms);
  }
  browserResults[`threads${threads}`] = { load_ms: loadMs, load_files_ms: filesMs, load_sessions_ms: loadMs - filesMs, dom_content_loaded_ms: domMs, interactive_ms: interactiveMs, first_motion_ms: firstMs, first_wait_ms: FIRST_WAIT_MS, encode_ms: pct(t.encode), generate_ms: pct(t.generate), decode_ms: pct(t.decode), total_ms: pct(t.total) };
  if (threads === 1 && manifest.sampling.guidance !== 1) {
    // the same prompts with the app's "Guided" switch off: one batch row per step instead of two
    await page.uncheck('[data-testid="guidance"]');
    const u = { encode: [], generate: [], decode: [], total: [] };
    for (let k = 0; k < WARMUP + prompts.length; k++) {
      const m = await generate(page, k < WARMUP ? prompts[k] : prompts[k - WARMUP], SEED);
      if (k < WARMUP) continue;
      u.encode.push(m.encode_ms);
      u.generate.push(m.generate_ms);
      u.decode.push(m.decode_ms);
      u.total.push(m.encode_ms + m.generate_ms + m.decode_ms);
    }
    browserResults.threads1_unguided = { guidance: 1, encode_ms: pct(u.encode), generate_ms: pct(u.generate), decode_ms: pct(u.decode), total_ms: pct(u.total) };
    await page.check('[data-testid="guidance"]');
  }
  if (threads === 1) {
    // the samples view: four seeds of one prompt, one batch (wall time from the click, in the page)
    await page.click('[data-testid="tab-samples"]');
    const sw = [], sg = [];
    for (let k = 0; k < WARMUP + prompts.length; k++) {
      const m = await generateSamples(page, k < WARMUP ? prompts[k] : prompts[k - WARMUP], SEED);
      if (k < WARMUP) continue;
      sw.push(m.ms);
      sg.push(m.generate);
    }
    browserResults.threads1_samples = { samples: 4, click_to_motions_ms: pct(sw), generate_ms: pct(sg) };
    await page.click('[data-testid="tab-single"]');
  }
  if (threads === 1) {
    // the benchmark page stays open, paused and still (it would otherwise redraw its playing motion
    // on these 2 cores while the other visits load)
    await page.evaluate(() => {
      const play = document.querySelector('[data-testid="play"]');
      if (play?.getAttribute("aria-label") === "Pause") play.click();
    });
    await untilStill(page);
    // a second visit in the same profile reads the model from the Cache API (and ORT's compiled WASM from the code cache)
    const again = await open(context, 1);
    cachedInteractiveMs = again.interactiveMs;
    Object.assign(browserResults.threads1, { interactive_cached_ms: cachedInteractiveMs, load_cached_ms: again.loadMs, load_cached_files_ms: again.filesMs });
    await again.page.close();
    // the same two visits in an incognito context: the model from the Cache API, ORT's WASM compiled again
    const incognito = await browser.newContext({ viewport });
    const incFirst = await open(incognito, 1);
    await incFirst.page.close();
    const inc = await open(incognito, 1);
    Object.assign(browserResults.threads1, { interactive_first_incognito_ms: incFirst.interactiveMs, interactive_cached_incognito_ms: inc.interactiveMs, load_cached_incognito_ms: inc.loadMs });
    await inc.page.close();
    await incognito.close();
    // memory: memoryRuns generations in one page
    console.log(`bench: memory, ${memoryRuns} generations in one page…`);
    const cdp = await context.newCDPSession(page);
    const start = await memory(page, cdp);
    const wasmTrace = [];
    for (let k = 0; k < memoryRuns; k++) {
      await generate(page, `${prompts[k % prompts.length]} ${k}`, k, false); // memory only: no need to wait for a still page
      if (k % 20 === 19) wasmTrace.push(await page.evaluate(() => window.__attt2m.wasmBytes));
    }
    const end = await memory(page, cdp);
    memoryResult = { generations: memoryRuns, start, end, wasm_bytes_every_20: wasmTrace };
  }
  if (errors.length) die(`page errors: ${errors.join(" | ")}`);
  await profile.close();
}
const playerResult = await playerBench();
const timelineResult = await timelineBench();
await browser.close();
stopServer();

const b1 = browserResults.threads1.total_ms.p50;
const results = {
  machine: { cpus: os.cpus().length, cpu_model: os.cpus()[0]?.model ?? "unknown", platform: `${os.platform()} ${os.release()}`, node: process.version, chromium: chromiumVersion, date: new Date().toISOString(), model_version: manifest.model_version, codes: CODES, frames: 4 * CODES, prompts: nPrompts, warmup: WARMUP, seed: SEED, loadavg_1m_at_start: loadAtStart, loadavg_1m_at_end: os.loadavg()[0] },
  browser: browserResults,
  onnxruntime: python.onnxruntime,
  ...(python.onnxruntime_unguided ? { onnxruntime_unguided: python.onnxruntime_unguided } : {}),
  torch: python.torch,
  ratios: { browser_over_onnxruntime: b1 / python.onnxruntime.total_ms.p50, browser_over_torch: python.torch.skipped ? null : b1 / python.torch.total_ms.p50 },
  memory: memoryResult,
  player: playerResult,
  timeline: timelineResult,
  generations_started_while_redrawing: notStill,
};
if (notStill) console.warn(`bench: ${notStill} generations started while the page was still redrawing (bench/still.mjs)`);
writeFileSync(path.join(root, "bench/results.json"), JSON.stringify(results, null, 2) + "\n");

// ---------- the table ----------
const row = (name, r) => `| ${name} | ${r.load_ms === undefined ? "" : r1(r.load_ms)} | ${["encode_ms", "generate_ms", "decode_ms", "total_ms"].map((k) => (r[k] ? `${r1(r[k].p50)} / ${r1(r[k].p95)}` : "")).join(" | ")} |`;
const mib = (n) => (n === null || n === undefined ? "n/a" : (n / 1048576).toFixed(1));
const table = [
  `Model \`${manifest.model_version}\`, ${4 * CODES}-frame motion (${CODES} codes), ${nPrompts} prompts, p50 / p95 in ms; ${os.cpus().length} × ${os.cpus()[0]?.model ?? "CPU"}, Chromium ${chromiumVersion}, ${results.machine.date.slice(0, 16)} UTC; 1-min load average ${loadAtStart.toFixed(2)} at the start, ${results.machine.loadavg_1m_at_end.toFixed(2)} at the end (the machine is shared).`,
  "",
  "| backend | load (ms) | text encoding | code generation | decoding | total |",
  "|---|---|---|---|---|---|",
  row("browser, ORT wasm, 1 thread", browserResults.threads1),
  row("browser, ORT wasm, 2 threads", browserResults.threads2),
  row("Python onnxruntime, 1 thread", python.onnxruntime),
  python.torch.skipped ? `| PyTorch (KV cache), 1 thread | not timed: ${torchSkipped} | | | | |` : row("PyTorch (KV cache), 1 thread", python.torch),
  ...(browserResults.threads1_unguided ? [row("browser, 1 thread, guidance off", browserResults.threads1_unguided)] : []),
  ...(python.onnxruntime_unguided ? [row("Python onnxruntime, 1 thread, guidance off", python.onnxruntime_unguided)] : []),
  "",
  manifest.sampling.guidance !== 1
    ? `Guidance ${manifest.sampling.guidance} (the manifest's) runs two batch rows per generator step (the caption and the empty caption); the rows "guidance off" are the app's "Guided" switch off (one row).`
    : "The manifest's guidance is 1: one batch row per generator step (a generator trained with cond_drop samples guided in two; a distilled one has the guidance in its weights).",
  `Ratios (total p50, browser 1 thread): browser / onnxruntime = **${results.ratios.browser_over_onnxruntime.toFixed(2)}**, browser / PyTorch = ${results.ratios.browser_over_torch === null ? `not timed (${torchSkipped})` : `**${results.ratios.browser_over_torch.toFixed(2)}**`}.`,
  `Opening the app (1 thread): the page is usable (DOMContentLoaded) after ${r1(browserResults.threads1.dom_content_loaded_ms)} ms; the model is ready (Generate enabled) after ${browserResults.threads1.interactive_ms} ms on a first visit (files ${r1(browserResults.threads1.load_files_ms)} ms, sessions ${r1(browserResults.threads1.load_sessions_ms)} ms) and ${cachedInteractiveMs} ms on a return visit (the same browser profile: files from the Cache API ${r1(browserResults.threads1.load_cached_files_ms)} ms, ORT's WASM from Chrome's code cache); in an incognito context, which keeps no compiled WASM, ${browserResults.threads1.interactive_first_incognito_ms} ms on a first visit and ${browserResults.threads1.interactive_cached_incognito_ms} ms on a return visit. The first motion of a first visit, asked for ${browserResults.threads1.first_wait_ms} ms after the model is ready: ${r1(browserResults.threads1.first_motion_ms)} ms (the later ones ${r1(browserResults.threads1.total_ms.p50)} ms p50).`,
  `Samples view (${browserResults.threads1_samples.samples} seeds of one prompt as one batch, 1 thread): ${r1(browserResults.threads1_samples.click_to_motions_ms.p50)} ms p50 from the click until all four motions are in (code generation ${r1(browserResults.threads1_samples.generate_ms.p50)} ms p50), against ${r1(browserResults.threads1.total_ms.p50)} ms for one motion.`,
  `Memory over ${memoryRuns} generations in one page (after GC): page JS heap ${mib(memoryResult.start.page_js_heap_bytes)} → ${mib(memoryResult.end.page_js_heap_bytes)} MiB, worker JS heap ${mib(memoryResult.start.worker_js_heap_bytes)} → ${mib(memoryResult.end.worker_js_heap_bytes)} MiB, WASM memory ${mib(memoryResult.start.wasm_bytes)} → ${mib(memoryResult.end.wasm_bytes)} MiB.`,
].join("\n");
console.log("\n" + table + "\n");
const playerTable = playerText(playerResult, hostLine());
console.log(playerTable + "\n");
const timelineTable = timelineText(timelineResult, hostLine());
console.log(timelineTable + "\n");
const docs = writeBlock("bench", table) && writeBlock("bench-player", playerTable) && writeBlock("bench-timeline", timelineTable);
console.log("bench: wrote bench/results.json" + (docs ? " and the tables in docs/bench.md" : ""));
process.exit(0);
