// A/B of app variants in headless Chromium, interleaved so that a shared machine's load hits all
// variants alike: for each round and each variant, a fresh browser context (empty cache) opens the
// app (first visit), runs AB_PROMPTS timed 196-frame generations (after the first one, timed apart as
// "first motion"), then opens it again in the same context (files from the Cache API). Prints the
// medians over all rounds.
//
//   node bench/ab.mjs LABEL=PUBLIC_DIR[,SRC_ROOT[,CONTEXT]] ...
//
// PUBLIC_DIR holds models/ (as BENCH_PUBLIC_DIR); SRC_ROOT is a checkout whose web/ is built
// (default: this one), e.g. a `git worktree` of an older commit for a web-only before/after.
// CONTEXT: `incognito` (default: Playwright's newContext) or `profile` (a new, empty browser profile
// on disk, as `npm run bench` uses: Chrome keeps ORT's compiled WASM there between visits).
// env: AB_ROUNDS (default 3), AB_PROMPTS (default 6), AB_PORT (first port, default 4180), CHROMIUM_PATH,
//      AB_MBPS: throttle the page's network to this many Mbit/s (CDP; the worker's fetches included)
//      AB_SETTLE_MS: wait after starting a browser before opening the app (default 4000)
//      AB_FIRST_WAIT_MS: wait after a first visit's model is ready before its first motion, the
//      column "first motion" (default 1500: a person typing)
import { chromium } from "@playwright/test";
import { untilStill } from "./still.mjs";
import { newProfile, settle } from "./profile.mjs";
import { spawn, execFileSync } from "node:child_process";
import os from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..");
const env = process.env;
const rounds = Number(env.AB_ROUNDS ?? 3);
const nPrompts = Number(env.AB_PROMPTS ?? 6);
const port0 = Number(env.AB_PORT ?? 4180);
const PROMPTS = ["a person walks forward and waves with the left hand", "a person runs in a circle clockwise", "a person jumps up and down", "a man kicks with the right leg", "someone sits down on a chair and stands up again", "a person turns around and walks away", "the person raises both arms above the head", "a person does jumping jacks"];
const variants = process.argv.slice(2).map((a, k) => {
  const [label, rest] = a.split("=");
  const [pub, src, context = "incognito"] = rest.split(",");
  if (!["incognito", "profile"].includes(context)) throw new Error(`${label}: CONTEXT is incognito or profile, not ${context}`);
  return { label, pub: path.resolve(pub), src: path.resolve(src || root), context, port: port0 + k };
});
if (!variants.length) throw new Error("usage: node bench/ab.mjs LABEL=PUBLIC_DIR[,SRC_ROOT] ...");
const servers = [];
process.on("exit", () => servers.forEach((s) => s.kill("SIGTERM")));
for (const v of variants) {
  v.out = path.join(os.tmpdir(), `attt2m-ab-${process.pid}-${v.label}`);
  const vite = path.join(v.src, "node_modules/vite/bin/vite.js");
  const e = { ...env, ATTT2M_PUBLIC_DIR: v.pub };
  execFileSync("node", [vite, "build", "--config", "web/vite.config.ts", "--logLevel", "warn", "--outDir", v.out], { cwd: v.src, env: e, stdio: "inherit" });
  servers.push(spawn("node", [vite, "preview", "--config", "web/vite.config.ts", "--outDir", v.out, "--port", String(v.port), "--strictPort", "--bypass-lock"], { cwd: v.src, env: e, stdio: "ignore" }));
  for (let t = 0; ; t++) {
    try {
      if ((await fetch(`http://localhost:${v.port}`)).ok) break;
    } catch {
      /* not up yet */
    }
    if (t > 300) throw new Error(`preview of ${v.label} did not answer`);
    await new Promise((r) => setTimeout(r, 100));
  }
  v.r = { interactive: [], interactive_cached: [], first_motion: [], files: [], sessions: [], sessions_cached: [], encode: [], generate: [], decode: [], total: [], wasm_mib: [] };
}
const launchOptions = {
  executablePath: env.CHROMIUM_PATH ?? "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
};
const viewport = { width: 1280, height: 800 };
const settleMs = Number(env.AB_SETTLE_MS ?? 4000);
const firstWaitMs = Number(env.AB_FIRST_WAIT_MS ?? 1500);
const browser = await chromium.launch(launchOptions);
await settle(settleMs);
/** A new context with an empty cache: incognito, or a browser profile of its own on disk (bench/profile.mjs). */
async function newContext(v) {
  if (v.context === "profile") return newProfile({ ...launchOptions, viewport }, settleMs);
  const context = await browser.newContext({ viewport });
  return { context, close: () => context.close() };
}
const mbps = Number(env.AB_MBPS ?? 0);
async function open(context, v) {
  const page = await context.newPage();
  if (mbps > 0) {
    const cdp = await context.newCDPSession(page);
    await cdp.send("Network.enable");
    await cdp.send("Network.emulateNetworkConditions", { offline: false, latency: 20, downloadThroughput: (mbps * 1e6) / 8, uploadThroughput: (mbps * 1e6) / 8 });
  }
  const t0 = Date.now();
  await page.goto(`http://localhost:${v.port}/?threads=1`);
  await page.waitForFunction(() => window.__attt2m?.ready === true || window.__attt2m?.error !== null, null, { timeout: 120_000, polling: 10 });
  const ms = Date.now() - t0;
  const info = await page.evaluate(() => ({ err: window.__attt2m.error, loadMs: window.__attt2m.loadMs, filesMs: window.__attt2m.filesMs }));
  if (info.err) throw new Error(`${v.label}: ${info.err}`);
  return { page, ms, ...info };
}
let notStill = 0; // generations started while the page still redrew (bench/still.mjs)
async function generate(page, prompt) {
  await page.evaluate(() => {
    window.__attt2m.last = null;
    const play = document.querySelector('[data-testid="play"]');
    if (play?.getAttribute("aria-label") === "Pause") play.click();
  });
  const { still } = await untilStill(page);
  if (!still) notStill++;
  await page.fill('[data-testid="prompt"]', prompt);
  await page.fill('[data-testid="seed"]', "0");
  await page.click('[data-testid="generate"]');
  await page.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 120_000, polling: 10 });
  return page.evaluate(() => ({ t: window.__attt2m.last.timings, n: window.__attt2m.last.tokens.length, wasm: window.__attt2m.wasmBytes }));
}
const loadStart = os.loadavg()[0];
for (let round = 0; round < rounds; round++) {
  for (const v of round % 2 ? [...variants].reverse() : variants) {
    const { context, close } = await newContext(v);
    const first = await open(context, v);
    v.r.interactive.push(first.ms);
    v.r.files.push(first.filesMs);
    v.r.sessions.push(first.loadMs - first.filesMs);
    await first.page.selectOption('[data-testid="length"]', "9.8");
    await settle(firstWaitMs);
    for (let k = 0; k <= nPrompts; k++) {
      const m = await generate(first.page, PROMPTS[k % PROMPTS.length]);
      if (m.n !== 49) throw new Error(`${v.label}: ${m.n} codes`);
      if (k === 0) {
        v.r.first_motion.push(m.t.encode_ms + m.t.generate_ms + m.t.decode_ms);
        continue;
      }
      v.r.encode.push(m.t.encode_ms);
      v.r.generate.push(m.t.generate_ms);
      v.r.decode.push(m.t.decode_ms);
      v.r.total.push(m.t.encode_ms + m.t.generate_ms + m.t.decode_ms);
      v.r.wasm_mib.push(m.wasm / 2 ** 20);
    }
    await first.page.close();
    const again = await open(context, v);
    v.r.interactive_cached.push(again.ms);
    v.r.sessions_cached.push(again.loadMs - again.filesMs);
    await again.page.close();
    await close();
    const last = (x, n = 1) => x.slice(-n).map((y) => y.toFixed(0)).join("/");
    // per round too, so that a run cut short still says something
    console.log(`ab: round ${round + 1} ${v.label}: ready ${last(v.r.interactive)} first, ${last(v.r.interactive_cached)} cached; first motion ${last(v.r.first_motion)}; totals ${last(v.r.total, nPrompts)} ms (load ${os.loadavg()[0].toFixed(2)})`);
  }
}
await browser.close();
const med = (xs) => {
  const s = [...xs].sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};
if (notStill) console.log(`ab: ${notStill} generations started while the page was still redrawing`);
console.log(`\nab: ${rounds} rounds x ${nPrompts} prompts${mbps > 0 ? `, network ${mbps} Mbit/s` : ""}, medians (ms); 1-min load average ${loadStart.toFixed(2)} at the start, ${os.loadavg()[0].toFixed(2)} at the end\n`);
console.log("| variant | ready, first visit | ready, cached | first motion | files | sessions | sessions, cached | encode | generate | decode | total | WASM MiB |");
console.log("|---|---|---|---|---|---|---|---|---|---|---|---|");
for (const v of variants) {
  const r = v.r;
  console.log(`| ${v.label} | ${[r.interactive, r.interactive_cached, r.first_motion, r.files, r.sessions, r.sessions_cached, r.encode, r.generate, r.decode, r.total, r.wasm_mib].map((x) => med(x).toFixed(1)).join(" | ")} |`);
}
process.exit(0);
