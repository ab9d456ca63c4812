// The samples view: one prompt with seeds s..s+3, side by side on one clock; "Use this one" makes a
// sample the main motion.
import { emptyGrid, mountCell } from "./cells";
import type { Player, SkeletonSpec } from "./player";
import type { Motion } from "./protocol";

export const SAMPLES = 4;

/** pool: as renderCompare's. */
export function renderSamples(root: HTMLElement, motions: Motion[], skel: SkeletonSpec, follow: boolean, onPick: (k: number) => void, pool: Player[] = []): Player[] {
  root.replaceChildren();
  root.dataset.count = String(SAMPLES);
  if (motions.length < 2) {
    emptyGrid(root, `Press Generate to see ${SAMPLES} samples of the prompt (seeds s to s+${SAMPLES - 1}) side by side.`);
    return [];
  }
  return motions.flatMap((m, k) => {
    const cap = document.createElement("figcaption");
    cap.className = "sample-caption";
    cap.dataset.testid = `sample-caption-${k}`;
    const label = document.createElement("span");
    label.textContent = `seed ${m.seed}`;
    const pick = document.createElement("button");
    pick.className = "chip";
    pick.dataset.testid = `sample-pick-${k}`;
    pick.textContent = "Use this one";
    pick.title = `Make the sample with seed ${m.seed} the main motion`;
    pick.addEventListener("click", () => onPick(k));
    cap.append(label, pick);
    return mountCell(root, cap, `sample-player-${k}`, m, skel, follow, pool);
  });
}
