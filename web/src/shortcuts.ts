// Keyboard shortcuts of the player; ignored while typing in a field or with a modifier held.

export interface ShortcutActions {
  toggle(): void; // Space
  step(frames: number): void; // ← / → (Shift: 10 frames)
  start(): void; // Home
  loop(): void; // L
  speed(delta: -1 | 1): void; // [ / ]
  follow(): void; // F
  show(): void; // B: body / skeleton / both
  newSample(): void; // N
}

export function installShortcuts(doc: Document, a: ShortcutActions): void {
  doc.addEventListener("keydown", (e) => {
    const t = e.target as HTMLElement;
    if (t.closest?.("input, textarea, select") || e.ctrlKey || e.metaKey || e.altKey) return;
    const run: Record<string, () => void> = {
      " ": a.toggle,
      ArrowLeft: () => a.step(e.shiftKey ? -10 : -1),
      ArrowRight: () => a.step(e.shiftKey ? 10 : 1),
      Home: a.start,
      l: a.loop,
      "[": () => a.speed(-1),
      "]": () => a.speed(1),
      f: a.follow,
      b: a.show,
      n: a.newSample,
    };
    const fn = run[e.key.length === 1 ? e.key.toLowerCase() : e.key];
    if (!fn) return;
    e.preventDefault();
    fn();
  });
}
