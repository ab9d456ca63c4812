// One playback clock shared by every player on the page (the compare view plays in sync):
// time in frames, play/pause, speed, loop, and a transient preview frame (heatmap hover). While a
// timeline of prompts is still arriving, `hold` is the last frame playback may reach: it waits
// there (still playing) until the next segment extends the motion.

export class Timeline {
  frame = 0; // fractional frame
  frames = 0; // length of the longest motion
  playing = false;
  speed = 1;
  loop = true;
  preview: number | null = null; // shown instead of `frame` while set
  hold: number | null = null; // playback waits at this frame (more of the motion is coming); null: none
  private last = 0;
  private readonly listeners = new Set<() => void>();

  constructor(public fps: number) {}

  onChange(fn: () => void): void {
    this.listeners.add(fn);
  }

  private emit(): void {
    this.listeners.forEach((fn) => fn());
  }

  /** The frame to display. */
  get shown(): number {
    return Math.floor(this.preview ?? this.frame);
  }

  reset(frames: number): void {
    this.frames = frames;
    this.frame = 0;
    this.preview = null;
    this.emit();
  }

  /** The motion grew (or shrank) to `frames`; the playhead stays where it is. */
  extend(frames: number): void {
    this.frames = frames;
    if (this.frame > Math.max(0, frames - 1)) this.frame = Math.max(0, frames - 1);
    this.emit();
  }

  toggle(): void {
    if (!this.playing && this.frame >= this.frames - 1 && this.hold === null) this.frame = 0;
    this.playing = !this.playing;
    this.emit();
  }

  seek(frame: number): void {
    this.frame = Math.max(0, Math.min(Math.max(0, this.frames - 1), frame));
    this.emit();
  }

  setSpeed(s: number): void {
    this.speed = s;
    this.emit();
  }

  /** Advances the clock; `now` in ms (requestAnimationFrame time). */
  tick(now: number): void {
    const dt = this.last ? Math.min(0.1, (now - this.last) / 1000) : 0;
    this.last = now;
    if (!this.playing || this.frames <= 1) return;
    let f = this.frame + dt * this.fps * this.speed;
    if (this.hold !== null && f >= this.hold) f = Math.max(this.frame, Math.min(this.hold, this.frames - 1)); // waits for the rest
    else if (f >= this.frames) {
      if (this.loop) f %= this.frames;
      else {
        f = this.frames - 1;
        this.playing = false;
      }
    }
    const changed = Math.floor(f) !== Math.floor(this.frame);
    this.frame = f;
    if (changed || !this.playing) this.emit();
  }
}
