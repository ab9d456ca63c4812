// The grid of captioned players that the compare and samples views share: one cell per motion,
// players reused from the previous render (a new WebGL context per cell costs hundreds of ms with
// software rendering), a note in a cell's place without WebGL.
import { Player, webglAvailable, type SkeletonSpec } from "./player";
import type { Motion } from "./protocol";

/** In the (empty) grid: what pressing Generate will show. */
export function emptyGrid(root: HTMLElement, text: string): void {
  const p = document.createElement("p");
  p.className = "empty";
  p.textContent = text;
  root.append(p);
}

/** One cell: its caption, then the player (from the pool, or new), or a note without WebGL. */
export function mountCell(root: HTMLElement, cap: HTMLElement, testid: string, m: Motion, skel: SkeletonSpec, follow: boolean, pool: Player[]): Player[] {
  const cell = document.createElement("figure");
  cell.className = "compare-cell";
  const wrap = document.createElement("div");
  wrap.className = "canvas-wrap";
  cell.append(cap, wrap);
  root.append(cell);
  if (!webglAvailable()) {
    const p = document.createElement("p");
    p.className = "empty";
    p.textContent = "No WebGL: the 3D player cannot be shown here.";
    wrap.append(p);
    return [];
  }
  const reused = pool.shift();
  const p = reused ?? new Player(wrap.appendChild(document.createElement("canvas")), skel);
  if (reused) {
    wrap.append(p.canvas); // the canvas keeps its WebGL context when it moves
    p.reparent();
  }
  p.canvas.dataset.testid = testid;
  p.follow = follow;
  p.setMotion(m);
  return [p];
}
