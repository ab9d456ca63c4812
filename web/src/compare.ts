// The word-swap view: one captioned player per prompt, the words that differ highlighted
// (prompt k against the first; the first against any other). All players follow one Timeline.
import { Player, webglAvailable, type SkeletonSpec } from "./player";
import { diffWords } from "./swaps";
import type { Motion } from "./protocol";

export function renderCompare(root: HTMLElement, motions: Motion[], skel: SkeletonSpec, follow: boolean): Player[] {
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
    const canvas = document.createElement("canvas");
    canvas.dataset.testid = `compare-player-${k}`;
    wrap.append(canvas);
    const p = new Player(canvas, skel);
    p.follow = follow;
    p.setMotion(m);
    return [p];
  });
}
