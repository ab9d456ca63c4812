// Attention heatmap: words (word pieces merged back to words, as typed) x generated motion tokens,
// for one cross-attention layer/head or their average; a bar per word shows its overall weight.
// Hovering a cell or column previews that token's time in the player; clicking seeks there.
import { promptWords, type Word } from "./text";

export interface HeatmapData {
  words: Word[];
  attention: Float32Array; // (nL, H, M, N) over word pieces
  nLayer: number;
  nHead: number;
  M: number;
  N: number;
  secondsPerToken: number; // frames_per_code / fps: the time axis
  startSeconds?: number; // the time of token 0 (a timeline's segment: where it starts in the motion); absent = 0
  unseen?: readonly string[]; // word forms the model was not trained on (underlined)
}

/** (M, W) word-level attention for layer l / head h (-1 = average), pieces of a word summed. */
export function wordAttention(d: HeatmapData, layer: number, head: number): Float32Array {
  const W = d.words.length;
  const out = new Float32Array(d.M * W);
  const layers = layer < 0 ? [...Array(d.nLayer).keys()] : [layer];
  const heads = head < 0 ? [...Array(d.nHead).keys()] : [head];
  const scale = 1 / (layers.length * heads.length);
  for (const l of layers) for (const h of heads) {
    const base = (l * d.nHead + h) * d.M * d.N;
    for (let k = 0; k < d.M; k++) d.words.forEach((w, wi) => {
      let s = 0;
      for (const p of w.pieces) s += d.attention[base + k * d.N + p];
      out[k * W + wi] += s * scale;
    });
  }
  return out;
}

/** Tick labels under the token columns, in seconds: every 1, 2, 5 or 10 s, whichever leaves room. */
function timeAxis(M: number, secondsPerToken: number, start = 0): HTMLElement {
  const axis = document.createElement("div");
  axis.className = "hm-row hm-axis";
  axis.dataset.testid = "heatmap-axis";
  const title = document.createElement("span");
  title.className = "hm-word";
  title.textContent = "time";
  const ticks = document.createElement("span");
  ticks.className = "hm-cells";
  const total = M * secondsPerToken;
  const step = [1, 2, 5, 10, 20].find((s) => total / s <= 8) ?? 30;
  const tickAt = new Map<number, number>(); // token -> the time it holds: token k spans [k, k + 1) * secondsPerToken
  for (let t = Math.ceil(start / step - 1e-9) * step; t < start + total; t += step) tickAt.set(Math.floor((t - start) / secondsPerToken + 1e-9), t);
  for (let k = 0; k < M; k++) {
    const t = document.createElement("span");
    t.className = "hm-tick";
    const at = tickAt.get(k);
    if (at !== undefined) t.textContent = `${at} s`;
    ticks.append(t);
  }
  axis.append(title, document.createElement("span"), ticks);
  return axis;
}

/** The colour scale: a cell's colour is its attention relative to the strongest cell shown. */
function legend(max: number): HTMLElement {
  const el = document.createElement("div");
  el.className = "hm-legend";
  el.dataset.testid = "heatmap-legend";
  const lo = document.createElement("span");
  lo.textContent = "0";
  const ramp = document.createElement("span");
  ramp.className = "hm-ramp";
  const hi = document.createElement("span");
  hi.textContent = max.toFixed(2);
  const what = document.createElement("span");
  what.className = "hm-legend-what";
  what.textContent = "attention of a token to a word (its word pieces summed); each row's bar: the word's share over the whole motion";
  el.append(lo, ramp, hi, what);
  return el;
}

export class Heatmap {
  private data: HeatmapData | null = null;
  private cols: HTMLElement[][] = []; // per token: its cells
  private playhead = -1;
  private hovered = -1;
  onHover: (token: number | null) => void = () => {};
  onPick: (token: number) => void = () => {};

  constructor(private readonly root: HTMLElement) {
    root.addEventListener("pointerleave", () => {
      this.mark(-1);
      this.onHover(null);
    });
  }

  set(data: HeatmapData | null, layer: number, head: number): void {
    this.data = data;
    this.root.replaceChildren();
    this.cols = [];
    this.playhead = -1;
    this.hovered = -1;
    if (!data) {
      const p = document.createElement("p");
      p.className = "empty";
      p.textContent = "Generate a motion to see which words each motion token attends to.";
      this.root.append(p);
      return;
    }
    const W = data.words.length;
    const A = wordAttention(data, layer, head);
    let max = 1e-9;
    for (const v of A) max = Math.max(max, v);
    const weight = new Float64Array(W);
    for (let k = 0; k < data.M; k++) for (let w = 0; w < W; w++) weight[w] += A[k * W + w] / data.M;
    const maxWeight = Math.max(1e-9, ...weight);

    const grid = document.createElement("div");
    grid.className = "hm-grid";
    grid.style.setProperty("--tokens", String(data.M));
    this.cols = Array.from({ length: data.M }, () => []);
    data.words.forEach((word, w) => {
      const row = document.createElement("div");
      row.className = "hm-row";
      row.dataset.word = word.text;
      row.dataset.testid = "heatmap-row";
      const label = document.createElement("span");
      label.className = "hm-word";
      label.textContent = word.text;
      label.title = `${word.text}: ${(weight[w] * 100).toFixed(1)}% of the attention`;
      if (promptWords(word.text).some((f) => data.unseen?.includes(f))) {
        label.classList.add("hm-unseen");
        label.title += " (a word the model was not trained on)";
      }
      const bar = document.createElement("span");
      bar.className = "hm-bar";
      const fill = document.createElement("span");
      fill.style.width = `${((weight[w] / maxWeight) * 100).toFixed(1)}%`;
      bar.append(fill);
      const cells = document.createElement("span");
      cells.className = "hm-cells";
      for (let k = 0; k < data.M; k++) {
        const c = document.createElement("span");
        c.className = "hm-cell";
        const v = A[k * W + w] / max;
        c.style.setProperty("--v", v.toFixed(3));
        c.dataset.token = String(k);
        c.title = `${word.text} · token ${k + 1}: ${A[k * W + w].toFixed(3)}`;
        cells.append(c);
        this.cols[k].push(c);
      }
      row.append(label, bar, cells);
      grid.append(row);
    });
    grid.append(timeAxis(data.M, data.secondsPerToken, data.startSeconds), legend(max));
    grid.addEventListener("pointerover", (ev) => {
      const k = (ev.target as HTMLElement).dataset.token;
      if (k === undefined) return;
      this.mark(Number(k));
      this.onHover(Number(k));
    });
    grid.addEventListener("click", (ev) => {
      const k = (ev.target as HTMLElement).dataset.token;
      if (k !== undefined) this.onPick(Number(k));
    });
    this.root.append(grid);
  }

  /** Marks the hovered column. */
  private mark(token: number): void {
    this.cols[this.hovered]?.forEach((c) => c.classList.remove("col"));
    this.hovered = token;
    this.cols[token]?.forEach((c) => c.classList.add("col"));
  }

  /** Highlights the column of the token being played. */
  setPlayhead(token: number): void {
    if (token === this.playhead || !this.data) return;
    this.cols[this.playhead]?.forEach((c) => c.classList.remove("now"));
    this.playhead = token;
    this.cols[token]?.forEach((c) => c.classList.add("now"));
  }
}
