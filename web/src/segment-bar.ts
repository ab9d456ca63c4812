// The scrub bar's segments (a timeline of prompts): one button per segment, as wide as its share
// of the motion, labelled with its prompt; the one under the playhead is marked, a click seeks to
// its start. Segments still being generated show as one "generating…" block after the last.

export interface BarSegment {
  text: string;
  start: number; // frames [start, end)
  end: number;
}

export class SegmentBar {
  private buttons: HTMLButtonElement[] = [];
  private current = -1;
  onPick: (segment: number) => void = () => {};

  constructor(private readonly root: HTMLElement) {}

  /** segments null: hidden (a single prompt). pending: segments still to come. */
  set(segments: readonly BarSegment[] | null, pending = 0): void {
    this.root.hidden = segments === null;
    this.buttons = [];
    this.current = -1;
    if (!segments) {
      this.root.replaceChildren();
      return;
    }
    const frames = segments.length ? segments[segments.length - 1].end : 0;
    // a block for what is still coming, sized as an average segment so far (at least 1 share)
    const coming = pending > 0 ? Math.max(frames / Math.max(1, segments.length), 1) * pending : 0;
    const total = frames + coming || 1;
    const pct = (n: number): string => `${((100 * n) / total).toFixed(3)}%`;
    this.buttons = segments.map((s, k) => {
      const b = document.createElement("button");
      b.type = "button";
      b.className = "seg-mark";
      b.dataset.testid = "segment-mark";
      b.dataset.start = String(s.start);
      b.dataset.end = String(s.end);
      b.style.width = pct(s.end - s.start);
      const label = document.createElement("span");
      label.textContent = `${k + 1} ${s.text}`;
      b.append(label);
      b.title = `Segment ${k + 1}: ${s.text}`;
      b.setAttribute("aria-label", `Segment ${k + 1}: ${s.text} (play from here)`);
      b.addEventListener("click", () => this.onPick(k));
      return b;
    });
    const parts: HTMLElement[] = [...this.buttons];
    if (coming > 0) {
      const p = document.createElement("span");
      p.className = "seg-pending";
      p.dataset.testid = "segment-pending";
      p.style.width = pct(coming);
      p.textContent = `generating ${pending} more…`;
      parts.push(p);
    }
    this.root.replaceChildren(...parts);
  }

  /** Marks the segment under the playhead. */
  setCurrent(k: number): void {
    if (k === this.current) return;
    this.buttons[this.current]?.removeAttribute("aria-current");
    this.current = k;
    this.buttons[k]?.setAttribute("aria-current", "true");
  }
}
