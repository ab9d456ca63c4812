// The word-swap view: one captioned player per prompt, the words that differ highlighted
// (prompt k against the first; the first against any other). All players follow one Timeline.
import { Player, webglAvailable, type SkeletonSpec } from "./player";
import { diffWords } from "./swaps";
import type { Motion } from "./protocol";

/** pool: players of the previous render, reused (a new WebGL context per cell costs hundreds of ms in
 * a software renderer); the ones not reused are the caller's to dispose. */
export function renderCompare(root: HTMLElement, motions: Motion[], skel: SkeletonSpec, follow: boolean, pool: Player[] = []): Player[] {
  root.replaceChildren();
  root.dataset.count = String(Math.max(2, motions.length));
  if (motions.length < 2) {
    const p = document.createElement("p");
    p.className = "empty";
    p.textContent = "Press Generate to play all prompts side by side with the same seed.";
    root.append(p);
    return [];
  }
  const gl = webglAvailable(); // without WebGL each cell says so in its player's place
  return motions.flatMap((m, k) => {
    const cell = document.createElement("figure");
    cell.className = "compare-cell";
    const cap = document.createElement("figcaption");
    cap.dataset.testid = `compare-caption-${k}`;
    const others = k === 0 ? motions.slice(1) : [motions[0]];
    const diffs = others.map((o) => diffWords(o.text, m.text)); // same split of m.text each time
    diffs[0].forEach((part, i) => {
      const s = document.createElement(diffs.some((d) => d[i].changed) ? "mark" : "span");
      s.textContent = part.text;
      cap.append(s);
    });
    const wrap = document.createElement("div");
    wrap.className = "canvas-wrap";
    cell.append(cap, wrap);
    root.append(cell);
    if (!gl) {
      const p = document.createElement("p");
      p.className = "empty";
      p.textContent = "No WebGL: the 3D player cannot be shown here.";
      wrap.append(p);
      return [];
    }
    return [placePlayer(wrap, `compare-player-${k}`, skel, follow, m, pool)];
  });
}

/** A player for one cell: one from the pool (its canvas moved here) or a new one. */
export function placePlayer(wrap: HTMLElement, testid: string, skel: SkeletonSpec, follow: boolean, m: Motion, pool: Player[]): Player {
  const reused = pool.shift();
  const p = reused ?? new Player(wrap.appendChild(document.createElement("canvas")), skel);
  if (reused) {
    wrap.append(p.canvas);
    p.reparent();
  }
  p.canvas.dataset.testid = testid;
  p.follow = follow;
  p.setMotion(m);
  return p;
}
