// The word-swap view: one captioned player per prompt, the words that differ highlighted
// (prompt k against the first; the first against any other). All players follow one Timeline.
import { emptyGrid, mountCell } from "./cells";
import type { Player, SkeletonSpec } from "./player";
import { diffWords } from "./swaps";
import type { Motion } from "./protocol";

/** pool: the previous render's players, reused (cells.ts); the ones not reused are the caller's to dispose. */
export function renderCompare(root: HTMLElement, motions: Motion[], skel: SkeletonSpec, follow: boolean, pool: Player[] = []): Player[] {
  root.replaceChildren();
  root.dataset.count = String(Math.max(2, motions.length));
  if (motions.length < 2) {
    emptyGrid(root, "Press Generate to play all prompts side by side with the same seed.");
    return [];
  }
  return motions.flatMap((m, k) => {
    const cap = document.createElement("figcaption");
    cap.dataset.testid = `compare-caption-${k}`;
    const others = k === 0 ? motions.slice(1) : [motions[0]];
    const diffs = others.map((o) => diffWords(o.text, m.text)); // same split of m.text each time
    diffs[0].forEach((part, i) => {
      const s = document.createElement(diffs.some((d) => d[i].changed) ? "mark" : "span");
      s.textContent = part.text;
      cap.append(s);
    });
    return mountCell(root, cap, `compare-player-${k}`, m, skel, follow, pool);
  });
}

