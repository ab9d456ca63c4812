// The page: wires the prompt controls, the inference worker, the players, the heatmap and the
// share/export buttons. Nothing here blocks on inference: the worker answers with messages.
import type { Manifest } from "./manifest";
import type { FromWorker, Motion, PhaseTimings, SegmentMotion, ToWorker } from "./protocol";
import { Player, webglAvailable } from "./player";
import { Timeline } from "./timeline";
import { Heatmap } from "./heatmap";
import { piecesToWords, vocabularyNote, wordsAsTyped } from "./text";
import { applySwap, findSwaps } from "./swaps";
import { renderCompare } from "./compare";
import { renderSamples, SAMPLES } from "./samples";
import { installShortcuts } from "./shortcuts";
import { readShare, withShow, writeShare, MAX_PROMPT_CHARS, SHOWS, VARIETY_MAX, VARIETY_MIN, type Show, type View } from "./share";
import { download, fileStem, motionBvh, motionJson, timelineJson } from "./export";
import { TimelinePanel } from "./timeline-panel";
import { SegmentBar } from "./segment-bar";
import { checkTimeline, finalFrames, segmentAt, toSpecs } from "./continuation";

const $ = <T extends HTMLElement = HTMLElement>(id: string): T => {
  const el = document.getElementById(id);
  if (!el) throw new Error(`index.html lacks #${id}`);
  return el as T;
};

const ui = {
  status: $("status"),
  modelInfo: $("model-info"),
  loadbar: $("loadbar"),
  loadFill: $("loadbar-fill"),
  loadText: $("loadbar-text"),
  prompt: $<HTMLTextAreaElement>("prompt"),
  generate: $<HTMLButtonElement>("generate"),
  newSample: $<HTMLButtonElement>("new-sample"),
  seed: $<HTMLInputElement>("seed"),
  length: $<HTMLSelectElement>("length"),
  guidance: $<HTMLInputElement>("guidance"),
  variety: $<HTMLInputElement>("variety"),
  varietyValue: $("variety-value"),
  guidancePick: $("guidance-pick"),
  swaps: $("swaps"),
  comparePrompts: $("compare-prompts"),
  variants: $("variants"),
  addVariant: $<HTMLButtonElement>("add-variant"),
  examples: $("examples"),
  share: $<HTMLButtonElement>("share"),
  bvh: $<HTMLButtonElement>("dl-bvh"),
  json: $<HTMLButtonElement>("dl-json"),
  views: $("views"),
  vocabNote: $("vocab-note"),
  viewSingle: $("view-single"),
  viewCompare: $("view-compare"),
  canvas: $<HTMLCanvasElement>("player"),
  play: $<HTMLButtonElement>("play"),
  scrub: $<HTMLInputElement>("scrub"),
  time: $("time"),
  speed: $<HTMLSelectElement>("speed"),
  loop: $<HTMLInputElement>("loop"),
  follow: $<HTMLInputElement>("follow"),
  show: $<HTMLSelectElement>("show"),
  hmLayer: $<HTMLSelectElement>("hm-layer"),
  hmHead: $<HTMLSelectElement>("hm-head"),
  hmPromptPick: $("hm-prompt-pick"),
  hmPrompt: $<HTMLSelectElement>("hm-prompt"),
  heatmap: $("heatmap"),
  stageMsg: $("stage-msg"),
  promptBlock: $("prompt-block"),
  lengthPick: $("length-pick"),
  timelinePanel: $("timeline-panel"),
  segbar: $("segbar"),
};

function stageMessage(title: string | null, detail = "", kind: "info" | "error" = "info"): void {
  ui.stageMsg.hidden = title === null;
  ui.stageMsg.dataset.kind = kind;
  const t = document.createElement("strong");
  t.textContent = title ?? "";
  const d = document.createElement("span");
  d.textContent = detail;
  ui.stageMsg.replaceChildren(t, d);
}

const EXAMPLES = [
  "a person walks forward and waves with the left hand",
  "a person runs in a circle clockwise",
  "a person jumps up and down",
  "a person walks backward slowly",
  "a man kicks with the right leg",
];

/** A timeline's segment in window.__attt2m.last (the e2e tests and the bench read it). */
interface LastSegment {
  text: string;
  seconds: number | null;
  seed: number;
  prefix: number;
  tokens: number[];
  start_frame: number;
  end_frame: number;
  ms: number; // when it arrived, from the click (ms)
  timings: PhaseTimings;
}
interface LastResult {
  text: string;
  seed: number;
  guidance: number;
  temperature: number;
  tokens: number[];
  joints: number[][][];
  timings: PhaseTimings;
  segments?: LastSegment[]; // a timeline's
}
/** Each arrival of a timeline's segment: when (ms from the click), the motion's frames then, and
 * the playback clock (whether it was playing, the frame shown). */
interface Arrival {
  index: number;
  ms: number;
  frames: number;
  playing: boolean;
  shown: number;
}
declare global {
  interface Window {
    __attt2m: { ready: boolean; error: string | null; last: LastResult | null; results: LastResult[]; manifest: Manifest | null; fromCache: boolean | null; renders: () => number; loadMs: number | null; filesMs: number | null; wasmBytes: number | null; arrivals: Arrival[] };
  }
}
window.__attt2m = { ready: false, error: null, last: null, results: [], manifest: null, fromCache: null, renders: () => Player.renders, loadMs: null, filesMs: null, wasmBytes: null, arrivals: [] };

type StatusKind = "info" | "busy" | "error" | "ok";
function setStatus(text: string, kind: StatusKind = "info", hint = ""): void {
  ui.status.textContent = hint ? `${text}. ${hint}` : text;
  ui.status.dataset.kind = kind;
}

let manifest: Manifest | null = null;
let view: View = "single";
let variants: string[] = []; // compare prompts after the main one
let motions: Motion[] = [];
let requestId = 0;
let requestPrompts = 1; // prompts in the newest request
let requestCodes: number | null = null; // the fixed length of the newest request (null = model decides)
let requestTimeline = false; // the newest request is a timeline
let motionCodes: number | null = null; // ... of the motions shown
let timeline = new Timeline(20);
let mainPlayer: Player | null = null;
// Without WebGL (webglAvailable) there is no 3D player: a message takes its place, and generating,
// the heatmap and the downloads work as always.
const NO_WEBGL_TITLE = "The 3D player needs WebGL, which this browser does not give the page";
const NO_WEBGL_DETAIL = "Turn on WebGL (or hardware acceleration) and reload. Generating, the heatmap and the BVH / JSON downloads still work.";
let comparePlayers: Player[] = [];
// what every player draws (body, skeleton or both); the URL's show=, absent = body
let show: Show = readShare(location.search).show ?? "body";
ui.show.value = show;
// the variety (sampling temperature) the next generation uses; the manifest's until the model is ready
let variety = Number(ui.variety.value);
let defaultVariety = variety;
let linkNotes: string[] = []; // what the link held that could not be used: said with the next result
const heatmap = new Heatmap(ui.heatmap);
// the timeline view: its panel, the scrub bar's segments, and the timeline shown (segments so far)
const panel = new TimelinePanel(ui.timelinePanel);
const segbar = new SegmentBar(ui.segbar);
interface ShownTimeline {
  count: number; // segments asked for
  seed: number;
  guidance: number;
  temperature: number;
  segments: SegmentMotion[]; // arrived so far, in order
  frames: number;
  joints: Float32Array; // the whole motion so far
  sentAt: number; // performance.now() of the request
}
let shownTimeline: ShownTimeline | null = null;
let heatmapSegment = -1; // the segment the heatmap shows (timeline view)
let heatmapStart = 0; // the frame the heatmap's column 0 starts at

// ---------- worker ----------
let failed = false;
function fatal(message: string, hint: string): void {
  failed = true;
  window.__attt2m.error = message;
  stageMessage(`Could not start: ${message}`, hint, "error");
  setStatus(`Could not start: ${message}`, "error", hint);
  ui.loadbar.hidden = true;
  for (const b of [ui.generate, ui.newSample]) b.disabled = true;
  document.body.classList.add("failed");
}

let worker: Worker | null = null;
function startWorker(): void {
  if (typeof WebAssembly !== "object" || typeof Worker !== "function") {
    fatal("this browser has no WebAssembly or Web Workers", "Use a current Chrome, Edge, Firefox or Safari.");
    return;
  }
  worker = new Worker(new URL("./worker.ts", import.meta.url), { type: "module" });
  worker.onerror = (e) => fatal(`the inference worker failed to start (${e.message || "script error"})`, "Reload the page; if it persists, rebuild with npm run demo.");
  worker.onmessage = (ev: MessageEvent<FromWorker>) => onWorker(ev.data);
  const threads = Number(new URLSearchParams(location.search).get("threads") ?? 1); // ORT wasm threads (benchmarks: ?threads=2)
  send({ type: "init", modelsUrl: new URL("models/", document.baseURI).href, threads: Number.isInteger(threads) && threads >= 1 && threads <= 16 ? threads : 1 });
  setStatus("Loading the model…", "busy");
}
const send = (m: ToWorker): void => worker?.postMessage(m);

const mb = (n: number): string => (n / 1048576).toFixed(1);

/** The bar under the header: model bytes while loading, motion tokens while generating. */
function progress(fraction: number | null, text = ""): void {
  ui.loadbar.hidden = fraction === null;
  ui.loadFill.style.width = `${((fraction ?? 0) * 100).toFixed(1)}%`;
  ui.loadText.textContent = text;
}

function onWorker(m: FromWorker): void {
  if (failed) return;
  switch (m.type) {
    case "progress":
      progress(m.loaded / m.total, `Model ${mb(m.loaded)} / ${mb(m.total)} MB`);
      setStatus(`Downloading the model: ${mb(m.loaded)} of ${mb(m.total)} MB`, "busy");
      break;
    case "manifest":
      // the three.js player (WebGL context, scene, skeleton) is built while the worker loads the
      // files and opens the sessions, on the other core; a still scene is not redrawn, so it
      // costs nothing after that (docs/bench.md, "What the app does for speed"). The worker posts this before
      // any "ready", so onReady finds the player built.
      if (!webglAvailable()) stageMessage(NO_WEBGL_TITLE, NO_WEBGL_DETAIL, "error");
      else {
        mainPlayer ??= new Player(ui.canvas, m.manifest.skeleton);
        mainPlayer.show = show;
      }
      break;
    case "ready":
      window.__attt2m.filesMs = m.filesMs;
      onReady(m.manifest, m.fromCache, m.loadMs);
      break;
    case "step":
      if (m.id === requestId && manifest && requestTimeline) {
        const max = manifest.generator.max_codes;
        setStatus(`Generating segment ${m.prompt + 1} of ${requestPrompts}: motion token ${m.step + 1}…`, "busy");
        progress((m.prompt + Math.min(1, m.step / max)) / requestPrompts, `segment ${m.prompt + 1} / ${requestPrompts}`);
      } else if (m.id === requestId && manifest) {
        const n = requestPrompts > 1 ? ` (prompt ${m.prompt + 1} of ${requestPrompts})` : "";
        setStatus(`Generating${n}: motion token ${m.step + 1}…`, "busy");
        const max = requestCodes ?? manifest.generator.max_codes;
        progress((m.prompt + Math.min(1, m.step / max)) / requestPrompts, `token ${m.step + 1} / ≤ ${max}`);
      }
      break;
    case "result":
      if (m.id === requestId) {
        progress(null);
        window.__attt2m.wasmBytes = m.wasmBytes;
        onResult(m.motions, m.ms);
      }
      break;
    case "segment":
      if (m.id === requestId) onSegment(m);
      break;
    case "superseded":
      break;
    case "error":
      if (m.id === null) fatal(m.message, m.hint);
      else if (m.id === requestId) {
        progress(null);
        if (requestTimeline) endTimeline(); // what arrived stays, playable to its end
        setStatus(`Could not generate: ${m.message}`, "error", m.hint);
      }
      break;
  }
}

function onReady(mf: Manifest, fromCache: boolean, ms: number): void {
  manifest = mf;
  window.__attt2m.manifest = mf;
  window.__attt2m.fromCache = fromCache;
  window.__attt2m.loadMs = ms;
  timeline = new Timeline(mf.skeleton.fps);
  timeline.onChange(syncTransport);
  progress(null);
  ui.modelInfo.textContent = `model ${mf.model_version} · ${mf.skeleton.name} ${mf.skeleton.n_joints} joints @ ${mf.skeleton.fps} fps`;
  ui.modelInfo.title = `trained on: ${mf.training_data}`;
  if (webglAvailable()) stageMessage("Type a prompt and press Generate", "or pick one of the examples");
  fillSelect(ui.hmLayer, mf.generator.n_layer_local, "layer");
  fillSelect(ui.hmHead, mf.generator.n_head, "head");
  ui.guidancePick.hidden = mf.sampling.guidance === 1; // a model without guidance has nothing to switch
  ui.guidancePick.title = ui.guidancePick.title.replace("Classifier-free guidance", `Classifier-free guidance (scale ${mf.sampling.guidance})`);
  for (const b of [ui.generate, ui.newSample]) b.disabled = false;
  window.__attt2m.ready = true;
  const s = readShare(location.search);
  defaultVariety = mf.sampling.temperature;
  setVariety(s.variety ?? defaultVariety);
  linkNotes = s.problems ?? [];
  const ready = `Model ready (${fromCache ? "from the browser cache" : "downloaded"}, ${(ms / 1000).toFixed(1)} s). Type a prompt and press Generate`;
  setStatus(linkNotes.length ? `${ready}; note: ${linkNotes.join("; ")}` : `${ready}.`, linkNotes.length ? "info" : "ok");
  if (s.view === "timeline" && (s.segments?.length || s.prompts?.length)) {
    // the link's timeline, as it was typed: a bad value is named by Generate, the rest kept
    panel.segments = s.segments ?? [{ text: s.prompts![0], length: "" }];
    ui.prompt.value = panel.segments[0]?.text ?? "";
    if (s.seed !== undefined) ui.seed.value = String(s.seed);
    if (s.guided !== undefined) ui.guidance.checked = s.guided;
    setView("timeline");
    generate();
  } else if (s.prompts?.length) {
    ui.prompt.value = s.prompts[0];
    variants = s.prompts.slice(1);
    if (s.seed !== undefined) ui.seed.value = String(s.seed);
    if (s.length) ui.length.value = [...ui.length.options].some((o) => o.value === s.length) ? s.length : "auto";
    if (s.guided !== undefined) ui.guidance.checked = s.guided;
    setView(s.view ?? (variants.length ? "compare" : "single"));
    generate();
  } else {
    if (!ui.prompt.value) ui.prompt.value = EXAMPLES[0]; // something to press Generate on
    if (s.view) setView(s.view);
    refreshSwaps();
  }
  refreshVocabNote();
}

function fillSelect(sel: HTMLSelectElement, n: number, what: string): void {
  sel.replaceChildren(new Option("average", "-1"), ...Array.from({ length: n }, (_, k) => new Option(`${what} ${k + 1}`, String(k))));
}

// ---------- generation ----------
function prompts(): string[] {
  const main = ui.prompt.value;
  return view === "compare" ? [main, ...variants] : view === "samples" ? Array.from({ length: SAMPLES }, () => main) : [main];
}

/** Classifier-free guidance on: the switch, or a model without one (guidance 1 samples one row). */
function guidedOn(): boolean {
  return ui.guidancePick.hidden || ui.guidance.checked;
}

function lengthCodes(): number | null {
  if (!manifest || ui.length.value === "auto") return null;
  const g = manifest.generator;
  const codes = Math.round((Number(ui.length.value) * manifest.skeleton.fps) / g.frames_per_code);
  return Math.max(1, Math.min(g.max_codes, codes));
}

/** The variety control shows v (and the slider steps so that it can hold v exactly). */
function setVariety(v: number): void {
  variety = v;
  const on = (step: number) => Math.abs((v - VARIETY_MIN) / step - Math.round((v - VARIETY_MIN) / step)) < 1e-9;
  ui.variety.min = String(Math.min(VARIETY_MIN, v)); // a manifest default outside the range widens it
  ui.variety.max = String(Math.max(VARIETY_MAX, v));
  ui.variety.step = on(0.05) ? "0.05" : on(0.01) ? "0.01" : "any";
  ui.variety.value = String(v);
  showVariety();
}

function showVariety(): void {
  const two = Math.abs(variety * 100 - Math.round(variety * 100)) < 1e-9;
  ui.varietyValue.textContent = (two ? variety.toFixed(2) : String(variety)) + (variety === defaultVariety ? " (default)" : "");
  ui.variety.setAttribute("aria-valuetext", `${ui.varietyValue.textContent}: lower is closer to the most likely motion, higher is more varied`);
}

function seedValue(): number | null {
  const s = ui.seed.value.trim();
  return /^-?\d{1,15}$/.test(s) ? Number(s) : null;
}

function generate(): void {
  if (!manifest) return;
  if (view === "timeline") return generateTimeline();
  requestTimeline = false;
  const ps = prompts();
  const bad = ps.findIndex((p) => p.trim().length === 0);
  if (bad >= 0) {
    setStatus(bad === 0 ? "Type a prompt first: describe a motion, e.g. “a person walks forward”" : `Prompt ${bad + 1} is empty: type something or remove it`, "error");
    return;
  }
  const seed = seedValue();
  if (seed === null) {
    setStatus(`Seed “${ui.seed.value.slice(0, 20)}” is not a whole number: use e.g. 0, 7 or 123456`, "error");
    return;
  }
  if (view === "compare" && ps.length < 2) {
    setStatus("Add a second prompt to compare (or click a swap suggestion)", "error");
    return;
  }
  endTimeline(); // a timeline still arriving ends where it is
  requestId += 1;
  requestCodes = lengthCodes();
  requestPrompts = ps.length;
  const guided = guidedOn();
  // the samples view: one prompt, seeds s..s+3 (one batch)
  const seeds = view === "samples" ? ps.map((_, k) => seed + k) : undefined;
  send({ type: "generate", id: requestId, prompts: ps.map((p) => p.slice(0, MAX_PROMPT_CHARS)), seed, seeds, codes: requestCodes, guidance: guided ? null : 1, temperature: variety });
  setStatus("Generating…", "busy");
  history.replaceState(null, "", writeShare({ prompts: ps, seed, length: ui.length.value, view, guided, show, variety }, { variety: defaultVariety }));
}

/** The timeline view's Generate: the panel's segments checked (every bad one named, on its row
 * and in the status line, nothing else changed), then one timeline request; its segments arrive
 * one by one (onSegment). */
function generateTimeline(): void {
  if (!manifest) return;
  const rows = panel.segments;
  const problems = checkTimeline(rows);
  panel.mark(problems);
  if (problems.length) {
    setStatus(`Could not generate the timeline: ${problems.map((p) => p.message).join("; ")}`, "error");
    panel.focusFirstProblem();
    return;
  }
  const seed = seedValue();
  if (seed === null) {
    setStatus(`Seed “${ui.seed.value.slice(0, 20)}” is not a whole number: use e.g. 0, 7 or 123456`, "error");
    return;
  }
  endTimeline(); // a timeline still arriving ends where it is
  requestId += 1;
  requestTimeline = true;
  requestCodes = null;
  requestPrompts = rows.length;
  const guided = guidedOn();
  const specs = toSpecs(rows).map((x) => ({ text: x.text.slice(0, MAX_PROMPT_CHARS), seconds: x.seconds }));
  window.__attt2m.arrivals = [];
  pendingTimeline = { count: specs.length, seed, sentAt: performance.now() };
  send({ type: "timeline", id: requestId, segments: specs, seed, guidance: guided ? null : 1, temperature: variety });
  setStatus(`Generating segment 1 of ${specs.length}…`, "busy");
  for (const b of [ui.share, ui.bvh, ui.json]) b.disabled = true; // until the whole motion is in
  history.replaceState(null, "", writeShare({ prompts: [rows[0].text], seed, length: "auto", view: "timeline", guided, show, variety, segments: rows }, { variety: defaultVariety }));
}
let pendingTimeline: { count: number; seed: number; sentAt: number } | null = null;

/** The timeline still arriving gets no more segments (an error, or another request): the ones in
 * are the whole of it, playable to the end and downloadable. */
function endTimeline(): void {
  if (!pendingTimeline) return;
  pendingTimeline = null;
  const t = shownTimeline;
  if (!t || t.segments.length === 0) return;
  t.count = t.segments.length;
  if (view === "timeline") {
    timeline.hold = null;
    showTimelineBar();
    for (const b of [ui.share, ui.bvh, ui.json]) b.disabled = false;
  }
}

/** A segment of the newest timeline is in: the whole motion so far replaces the one shown;
 * playback starts with the first segment and waits, if it gets there, before the frames that the
 * next segment will still change (continuation.ts finalFrames). */
function onSegment(m: Extract<FromWorker, { type: "segment" }>): void {
  if (!manifest || !pendingTimeline) return;
  const k = m.segment.index;
  const first = k === 0;
  const prev = first ? [] : (shownTimeline?.segments ?? []);
  shownTimeline = { count: m.count, seed: pendingTimeline.seed, guidance: m.guidance, temperature: m.temperature, segments: [...prev.slice(0, k), m.segment], frames: m.frames, joints: m.joints, sentAt: pendingTimeline.sentAt };
  const done = k === m.count - 1;
  const ms = performance.now() - pendingTimeline.sentAt;
  window.__attt2m.wasmBytes = m.wasmBytes;
  if (view === "timeline") {
    if (first) {
      mainPlayer?.setMotion(shownTimeline);
      if (webglAvailable()) stageMessage(null);
      timeline.reset(m.frames);
    } else {
      mainPlayer?.updateMotion(shownTimeline);
      timeline.extend(m.frames);
    }
    timeline.hold = done ? null : finalFrames(m.frames);
    if (first && !timeline.playing) timeline.toggle();
    showTimelineBar();
    heatmapSegment = -1; // redrawn for the segment under the playhead
    followPlayhead(timeline.shown);
  }
  window.__attt2m.arrivals.push({ index: k, ms, frames: m.frames, playing: timeline.playing, shown: timeline.shown });
  const segs = shownTimeline.segments;
  const fps = manifest.skeleton.fps;
  if (!done) {
    progress((k + 1) / m.count, `segment ${k + 2} / ${m.count}`);
    setStatus(`Segment ${k + 1} of ${m.count} ready (${m.segment.tokens.length} tokens, ${((m.segment.end - m.segment.start) / fps).toFixed(1)} s), playing; generating segment ${k + 2}…`, "busy");
    return;
  }
  progress(null);
  pendingTimeline = null;
  const J = manifest.skeleton.n_joints;
  const tokens = segs.flatMap((x) => x.tokens);
  const sum = (f: (t: PhaseTimings) => number) => segs.reduce((a, x) => a + f(x.timings), 0);
  const arrivals = window.__attt2m.arrivals;
  window.__attt2m.last = {
    text: segs[0].text, seed: shownTimeline.seed, guidance: m.guidance, temperature: m.temperature, tokens,
    joints: toNested({ frames: m.frames, joints: m.joints }, J),
    timings: { encode_ms: sum((t) => t.encode_ms), generate_ms: sum((t) => t.generate_ms), decode_ms: sum((t) => t.decode_ms) },
    segments: segs.map((x, i) => ({ text: x.text, seconds: x.seconds, seed: x.seed, prefix: x.prefix, tokens: x.tokens, start_frame: x.start, end_frame: x.end, ms: arrivals.find((a) => a.index === i)?.ms ?? NaN, timings: x.timings })),
  };
  window.__attt2m.results = [window.__attt2m.last];
  const notes: string[] = [];
  segs.forEach((x, i) => {
    if (x.truncated) notes.push(`segment ${i + 1} was cut to its first ${manifest!.text.max_tokens - 2} word pieces`);
    if (x.pieces.includes("[UNK]")) notes.push(`segment ${i + 1}: some characters were not recognised ([UNK])`);
    const vocab = vocabularyNote(x.text, manifest!.text.vocabulary);
    if (vocab) notes.push(`segment ${i + 1}: ${vocab.text}`);
  });
  notes.push(...linkNotes);
  linkNotes = [];
  setStatus(`Generated ${segs.length} segments, ${tokens.length} tokens, ${(m.frames / fps).toFixed(1)} s in ${(ms / 1000).toFixed(1)} s${notes.length ? `; note: ${notes.join("; ")}` : ""}`, notes.length ? "info" : "ok");
  for (const b of [ui.share, ui.bvh, ui.json]) b.disabled = false;
}

/** The scrub bar's segments and the heatmap's segment pick, for the timeline shown. */
function showTimelineBar(): void {
  const t = view === "timeline" ? shownTimeline : null;
  segbar.set(t ? t.segments.map((x) => ({ text: x.text, start: x.start, end: x.end })) : null, t ? t.count - t.segments.length : 0);
  if (t) ui.hmPrompt.replaceChildren(...t.segments.map((x, k) => new Option(`${k + 1}: ${x.text.slice(0, 40)}`, String(k))));
}

/** The timeline view follows the playhead: the scrub bar's segment, and the heatmap shows the
 * segment under it (its words against its codes), its column under the playhead outlined. */
function followPlayhead(f: number): void {
  const t = shownTimeline;
  if (!t || !manifest) return;
  const k = segmentAt(t.segments, f);
  segbar.setCurrent(k);
  if (k !== heatmapSegment && k >= 0) {
    heatmapSegment = k;
    ui.hmPrompt.value = String(k);
    showHeatmap();
  }
}

function toNested(m: { frames: number; joints: Float32Array }, J: number): number[][][] {
  return Array.from({ length: m.frames }, (_, t) => Array.from({ length: J }, (_, j) => Array.from(m.joints.subarray((t * J + j) * 3, (t * J + j) * 3 + 3))));
}

function onResult(ms: Motion[], elapsed: number): void {
  if (!manifest) return;
  window.__attt2m.arrivals = [];
  motions = ms;
  motionCodes = requestCodes;
  const J = manifest.skeleton.n_joints;
  const results = ms.map((m) => ({ text: m.text, seed: m.seed, guidance: m.guidance, temperature: m.temperature, tokens: m.tokens, joints: toNested(m, J), timings: m.timings }));
  window.__attt2m.results = results;
  window.__attt2m.last = results[0];
  const notes: string[] = [];
  if (ms.some((m) => m.truncated)) notes.push(`the prompt was cut to the first ${manifest.text.max_tokens - 2} word pieces`);
  if (ms.some((m) => m.pieces.includes("[UNK]"))) notes.push("some characters were not recognised ([UNK])");
  const vocab = vocabularyNote(ms[0].text, manifest.text.vocabulary);
  if (vocab) notes.push(vocab.text);
  notes.push(...linkNotes);
  linkNotes = [];
  const secs = (ms[0].frames / manifest.skeleton.fps).toFixed(1);
  setStatus(`Generated ${ms.length > 1 ? `${ms.length} motions` : `${ms[0].tokens.length} tokens, ${secs} s`} in ${(elapsed / 1000).toFixed(1)} s${notes.length ? `; note: ${notes.join("; ")}` : ""}`, notes.length ? "info" : "ok");
  for (const b of [ui.share, ui.bvh, ui.json]) b.disabled = false;
  showMotions();
  // one column (a phone): the controls are above the player, so bring the motion into view
  if (matchMedia("(max-width: 860px)").matches) ui.views.scrollIntoView({ block: "nearest", behavior: "smooth" });
  if (view === "timeline") return; // the single / compare result waits for its view
  timeline.hold = null;
  timeline.reset(Math.max(...ms.map((m) => m.frames)));
  if (!timeline.playing) timeline.toggle();
}

// ---------- views ----------
function setView(v: View): void {
  const crossed = (v === "timeline") !== (view === "timeline"); // another motion on the clock
  view = v;
  document.querySelectorAll<HTMLButtonElement>(".tabs [data-view]").forEach((b) => b.setAttribute("aria-selected", String(b.dataset.view === v)));
  ui.viewSingle.hidden = v !== "single" && v !== "timeline"; // the timeline plays in the single player
  ui.viewCompare.hidden = v === "single" || v === "timeline"; // the compare and the samples views share this grid
  ui.comparePrompts.hidden = v !== "compare";
  ui.hmPromptPick.hidden = v === "single";
  // the timeline view: the panel instead of the prompt, its length, the swaps and the examples
  const tl = v === "timeline";
  ui.timelinePanel.hidden = !tl;
  ui.promptBlock.hidden = tl;
  ui.lengthPick.hidden = tl;
  ui.swaps.hidden = tl;
  ui.hmPromptPick.firstChild!.textContent = tl ? "Segment " : "Prompt "; // the heatmap's pick
  ui.examples.closest("details")!.hidden = tl;
  if (tl && panel.segments.length === 0) {
    // a first timeline: the prompt (and its length), then something to continue it with
    panel.segments = [{ text: ui.prompt.value, length: ui.length.value === "auto" ? "" : ui.length.value }, { text: "jumps in place", length: "2" }];
  }
  if (crossed) {
    const frames = tl ? (shownTimeline?.frames ?? 0) : Math.max(0, ...motions.map((m) => m.frames));
    timeline.hold = tl && shownTimeline && shownTimeline.segments.length < shownTimeline.count ? finalFrames(frames) : null;
    timeline.reset(frames);
    heatmapSegment = -1;
    const has = tl ? !!shownTimeline && !pendingTimeline : motions.length > 0;
    for (const b of [ui.share, ui.bvh, ui.json]) b.disabled = !has;
  }
  document.body.dataset.view = v;
  if (v === "compare" && variants.length === 0) {
    const s = findSwaps(ui.prompt.value)[0];
    variants = [s ? applySwap(ui.prompt.value, s) : ui.prompt.value];
  }
  renderVariants();
  refreshSwaps();
  showMotions();
}

function renderVariants(): void {
  ui.variants.replaceChildren(
    ...variants.map((v, k) => {
      const row = document.createElement("div");
      row.className = "variant";
      const input = document.createElement("input");
      input.type = "text";
      input.value = v;
      input.maxLength = MAX_PROMPT_CHARS;
      input.dataset.testid = `variant-${k + 1}`;
      input.setAttribute("aria-label", `Prompt ${k + 2}`);
      input.addEventListener("input", () => (variants[k] = input.value));
      input.addEventListener("keydown", (e) => e.key === "Enter" && generate());
      const rm = document.createElement("button");
      rm.textContent = "×";
      rm.title = "Remove this prompt";
      rm.addEventListener("click", () => {
        variants.splice(k, 1);
        renderVariants();
      });
      row.append(input, rm);
      return row;
    }),
  );
  ui.addVariant.disabled = variants.length >= 3;
}

/** Says which of the prompt's words the model has never seen (the manifest's text.vocabulary). */
function refreshVocabNote(): void {
  const n = manifest ? vocabularyNote(ui.prompt.value, manifest.text.vocabulary) : null;
  ui.vocabNote.hidden = !n;
  ui.vocabNote.textContent = n ? n.text[0].toUpperCase() + n.text.slice(1) + "." : "";
}

function refreshSwaps(): void {
  const swaps = findSwaps(ui.prompt.value);
  ui.swaps.replaceChildren();
  if (!swaps.length) return;
  const lbl = document.createElement("span");
  lbl.className = "lbl";
  lbl.textContent = "Swap:";
  ui.swaps.append(lbl);
  for (const s of swaps) {
    const b = document.createElement("button");
    b.className = "chip";
    b.dataset.testid = "swap";
    b.textContent = `${s.from} → ${s.to}`;
    b.title = `Compare with “${applySwap(ui.prompt.value, s)}”`;
    b.addEventListener("click", () => {
      const swapped = applySwap(ui.prompt.value, s);
      if (view !== "compare") {
        variants = [swapped];
        setView("compare");
      } else if (!variants.includes(swapped)) {
        if (variants.length >= 3) variants.pop();
        variants.push(swapped);
        renderVariants();
      }
      generate();
    });
    ui.swaps.append(b);
  }
}

function showMotions(): void {
  if (!manifest) return;
  const skel = manifest.skeleton;
  const pool = comparePlayers; // reused by the new cells; the rest disposed below
  comparePlayers = [];
  ui.viewCompare.replaceChildren();
  if (view === "compare") {
    const shown = motions.length > 1 ? motions : [];
    comparePlayers = renderCompare(ui.viewCompare, shown, skel, ui.follow.checked, pool);
    ui.hmPrompt.replaceChildren(...shown.map((m, k) => new Option(`${k + 1}: ${m.text.slice(0, 40)}`, String(k))));
  } else if (view === "samples") {
    const shown = motions.length > 1 ? motions : [];
    comparePlayers = renderSamples(ui.viewCompare, shown, skel, ui.follow.checked, pickSample, pool);
    ui.hmPrompt.replaceChildren(...shown.map((m, k) => new Option(`seed ${m.seed}`, String(k))));
  }
  pool.forEach((p) => p.dispose());
  comparePlayers.forEach((p) => (p.show = show));
  const main = view === "timeline" ? shownTimeline : (motions[0] ?? null);
  mainPlayer?.setMotion(main);
  if (main && webglAvailable()) stageMessage(null);
  showTimelineBar();
  heatmapSegment = -1;
  if (view === "timeline") followPlayhead(timeline.shown);
  showHeatmap();
}

/** The motion the heatmap and the downloads are about: the heatmap's prompt pick in the compare and
 * samples views, else the one shown. */
function current(): Motion | undefined {
  const k = view !== "single" ? Math.min(Number(ui.hmPrompt.value || 0), motions.length - 1) : 0;
  return motions[k];
}

/** The samples view's "Use this one": that sample becomes the main motion, its seed in the URL. */
function pickSample(k: number): void {
  const m = motions[k];
  if (!m || !manifest) return;
  ui.seed.value = String(m.seed);
  setVariety(m.temperature);
  motions = [m];
  const r = window.__attt2m.results[k];
  window.__attt2m.results = r ? [r] : [];
  window.__attt2m.last = r ?? null;
  setView("single");
  timeline.reset(m.frames);
  if (!timeline.playing) timeline.toggle();
  history.replaceState(null, "", writeShare({ prompts: [m.text], seed: m.seed, length: ui.length.value, view: "single", guided: guidedOn(), show, variety: m.temperature }, { variety: defaultVariety }));
  setStatus(`The sample with seed ${m.seed} is now the main motion`, "ok");
}

function showHeatmap(): void {
  heatmapStart = 0;
  if (manifest && view === "timeline") {
    // the segment under the playhead (followPlayhead), or the one picked
    const t = shownTimeline;
    const seg = t?.segments[Math.max(0, Math.min(Number(ui.hmPrompt.value || 0), t.segments.length - 1))];
    if (!seg) return heatmap.set(null, -1, -1);
    heatmapStart = seg.start;
    const g = manifest.generator;
    heatmap.set({ words: wordsAsTyped(seg.text, piecesToWords(seg.pieces)), attention: seg.attention, nLayer: g.n_layer_local, nHead: g.n_head, M: seg.tokens.length, N: seg.pieces.length, secondsPerToken: g.frames_per_code / manifest.skeleton.fps, startSeconds: seg.start / manifest.skeleton.fps, unseen: vocabularyNote(seg.text, manifest.text.vocabulary)?.unseen }, Number(ui.hmLayer.value), Number(ui.hmHead.value));
    return;
  }
  if (!manifest || !motions.length) {
    heatmap.set(null, -1, -1);
    return;
  }
  const m = current()!;
  const words = wordsAsTyped(m.text, piecesToWords(m.pieces));
  const g = manifest.generator;
  heatmap.set({ words, attention: m.attention, nLayer: g.n_layer_local, nHead: g.n_head, M: m.tokens.length, N: m.pieces.length, secondsPerToken: g.frames_per_code / manifest.skeleton.fps, unseen: vocabularyNote(m.text, manifest.text.vocabulary)?.unseen }, Number(ui.hmLayer.value), Number(ui.hmHead.value));
}

// ---------- playback ----------
function syncTransport(): void {
  const f = timeline.shown;
  ui.scrub.max = String(Math.max(0, timeline.frames - 1));
  ui.scrub.value = String(f);
  ui.time.textContent = `${(f / timeline.fps).toFixed(2)} / ${(timeline.frames / timeline.fps).toFixed(2)} s`;
  ui.play.textContent = timeline.playing ? "❚❚" : "▶";
  ui.play.setAttribute("aria-label", timeline.playing ? "Pause" : "Play");
  ui.loop.checked = timeline.loop;
  ui.speed.value = String(timeline.speed);
}

/** What the players draw: every player, and the URL (only its show=). */
function setShow(s: Show): void {
  show = s;
  ui.show.value = s;
  if (mainPlayer) mainPlayer.show = s;
  comparePlayers.forEach((p) => (p.show = s));
  history.replaceState(null, "", location.pathname + withShow(location.search, s));
}

function animate(now: number): void {
  timeline.tick(now);
  const f = timeline.shown;
  if (view === "single" || view === "timeline") {
    mainPlayer?.setFrame(f);
    mainPlayer?.render(now);
  } else comparePlayers.forEach((p) => (p.setFrame(f), p.render(now)));
  if (view === "timeline") followPlayhead(f);
  if (manifest) heatmap.setPlayhead(Math.floor((f - heatmapStart) / manifest.generator.frames_per_code));
  requestAnimationFrame(animate);
}

// ---------- events ----------
ui.generate.addEventListener("click", generate);
ui.newSample.addEventListener("click", () => {
  ui.seed.value = String(crypto.getRandomValues(new Uint32Array(1))[0]);
  generate();
});
ui.prompt.addEventListener("input", () => (refreshSwaps(), refreshVocabNote()));
ui.variety.addEventListener("input", () => {
  variety = Number(ui.variety.value);
  showVariety();
});
ui.prompt.addEventListener("keydown", (e) => {
  if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) {
    e.preventDefault();
    generate();
  }
});
ui.addVariant.addEventListener("click", () => {
  if (variants.length >= 3) return;
  const s = findSwaps(ui.prompt.value)[variants.length];
  variants.push(s ? applySwap(ui.prompt.value, s) : ui.prompt.value);
  renderVariants();
});
document.querySelectorAll<HTMLButtonElement>(".tabs [data-view]").forEach((b) => b.addEventListener("click", () => setView(b.dataset.view as View)));
ui.play.addEventListener("click", () => timeline.toggle());
ui.scrub.addEventListener("input", () => {
  timeline.playing = false;
  timeline.seek(Number(ui.scrub.value));
});
ui.speed.addEventListener("change", () => timeline.setSpeed(Number(ui.speed.value)));
ui.loop.addEventListener("change", () => (timeline.loop = ui.loop.checked));
ui.show.addEventListener("change", () => setShow(ui.show.value as Show));
ui.follow.addEventListener("change", () => {
  if (mainPlayer) mainPlayer.follow = ui.follow.checked;
  comparePlayers.forEach((p) => (p.follow = ui.follow.checked));
});
for (const s of [ui.hmLayer, ui.hmHead]) s.addEventListener("change", showHeatmap);
ui.hmPrompt.addEventListener("change", () => {
  // the timeline view: a segment picked plays from its start (and the heatmap follows it there)
  const seg = view === "timeline" ? shownTimeline?.segments[Number(ui.hmPrompt.value)] : undefined;
  if (seg) timeline.seek(seg.start);
  showHeatmap();
});
segbar.onPick = (k) => {
  const seg = shownTimeline?.segments[k];
  if (seg) timeline.seek(seg.start);
};
panel.onGenerate = generate;
heatmap.onHover = (k) => {
  if (!manifest) return;
  timeline.preview = k === null ? null : heatmapStart + k * manifest.generator.frames_per_code;
  syncTransport();
};
heatmap.onPick = (k) => {
  if (!manifest) return;
  timeline.playing = false;
  timeline.seek(heatmapStart + k * manifest.generator.frames_per_code);
};
ui.share.addEventListener("click", async () => {
  const url = location.href;
  try {
    await navigator.clipboard.writeText(url);
    setStatus("Link copied: opening it reproduces this motion", "ok");
  } catch {
    setStatus(`Copy this link: ${url}`, "info");
  }
});
ui.bvh.addEventListener("click", () => {
  const t = view === "timeline" ? shownTimeline : null;
  if (t && manifest) {
    const first = t.segments[0];
    download(`${fileStem(`${first.text} then ${t.segments.length - 1} more`, t.seed)}.bvh`, motionBvh({ text: first.text, seed: t.seed, tokens: t.segments.flatMap((x) => x.tokens), frames: t.frames, joints: t.joints }, manifest.skeleton.fps, manifest.skeleton.parents, manifest.skeleton.joint_names, manifest.skeleton.rig), "text/plain");
    return;
  }
  const m = current();
  if (!m || !manifest) return;
  download(`${fileStem(m.text, m.seed)}.bvh`, motionBvh(m, manifest.skeleton.fps, manifest.skeleton.parents, manifest.skeleton.joint_names, manifest.skeleton.rig), "text/plain");
});
ui.json.addEventListener("click", () => {
  const t = view === "timeline" ? shownTimeline : null;
  if (t && manifest) {
    // the whole motion's fields, as attt2m generate --then writes them, and its segments
    const first = t.segments[0];
    const sampling = { temperature: t.temperature, top_k: manifest.sampling.top_k, min_codes: manifest.sampling.min_codes, max_codes: manifest.generator.max_codes, guidance: t.guidance };
    const segments = t.segments.map((x) => ({ text: x.text, seconds: x.seconds, start_frame: x.start, end_frame: x.end, tokens: x.tokens, ...(x.residualCodes ? { residual_codes: x.residualCodes } : {}) }));
    const residualCodes = t.segments.every((x) => x.residualCodes) ? t.segments.flatMap((x) => x.residualCodes!) : null;
    download(`${fileStem(`${first.text} then ${t.segments.length - 1} more`, t.seed)}.json`, timelineJson({ text: first.text, seed: t.seed, tokens: segments.flatMap((x) => x.tokens), residualCodes, frames: t.frames, joints: t.joints }, { fps: manifest.skeleton.fps, J: manifest.skeleton.n_joints, skeleton: manifest.skeleton.name, sampling }, segments), "application/json");
    return;
  }
  const m = current();
  if (!m || !manifest) return;
  const codes = motionCodes;
  const sampling = { temperature: m.temperature, top_k: manifest.sampling.top_k, min_codes: codes ?? manifest.sampling.min_codes, max_codes: codes ?? manifest.generator.max_codes, guidance: m.guidance };
  download(`${fileStem(m.text, m.seed)}.json`, motionJson(m, { fps: manifest.skeleton.fps, J: manifest.skeleton.n_joints, skeleton: manifest.skeleton.name, sampling }), "application/json");
});
const speeds = [...ui.speed.options].map((o) => Number(o.value));
installShortcuts(document, {
  toggle: () => timeline.toggle(),
  step: (d) => {
    timeline.playing = false;
    timeline.seek(timeline.shown + d);
  },
  start: () => timeline.seek(0),
  loop: () => {
    timeline.loop = !timeline.loop;
    syncTransport();
  },
  speed: (d) => {
    const i = speeds.indexOf(timeline.speed);
    timeline.setSpeed(speeds[Math.max(0, Math.min(speeds.length - 1, (i < 0 ? speeds.indexOf(1) : i) + d))]);
  },
  follow: () => ui.follow.click(),
  show: () => setShow(SHOWS[(SHOWS.indexOf(show) + 1) % SHOWS.length]),
  newSample: () => !ui.newSample.disabled && ui.newSample.click(),
});

for (const ex of EXAMPLES) {
  const li = document.createElement("li");
  const b = document.createElement("button");
  b.className = "link";
  b.textContent = ex;
  b.addEventListener("click", () => {
    ui.prompt.value = ex;
    refreshSwaps();
    refreshVocabNote();
    if (manifest) generate();
  });
  li.append(b);
  ui.examples.append(li);
}

startWorker();
requestAnimationFrame(animate);
