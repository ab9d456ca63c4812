// The timeline panel: the segments of a timeline of prompts as rows the user adds, removes,
// reorders and edits (each a prompt and a length in seconds, empty = the model decides). Values are
// kept exactly as typed (a bad one is named by continuation.ts checkTimeline and marked on its row,
// the others untouched). Keyboard: Tab through the fields and buttons, Alt+↑ / Alt+↓ in a row's
// fields move it, Enter generates.
import { MAX_SEGMENTS, type TimelineProblem } from "./continuation";

/** A segment as typed: its prompt and its length ("" = the model decides). */
export interface SegmentRow {
  text: string;
  length: string;
}

const MAX_TEXT = 5000;

export class TimelinePanel {
  private rows: SegmentRow[] = [];
  private problems: TimelineProblem[] = [];
  private readonly list: HTMLOListElement;
  private readonly addButton: HTMLButtonElement;
  onGenerate: () => void = () => {};
  onChange: () => void = () => {};

  constructor(root: HTMLElement) {
    this.list = document.createElement("ol");
    this.list.className = "tl-list";
    this.list.dataset.testid = "segments";
    this.addButton = document.createElement("button");
    this.addButton.type = "button";
    this.addButton.dataset.testid = "segment-add";
    this.addButton.textContent = "+ Add segment";
    this.addButton.addEventListener("click", () => this.add());
    root.append(this.list, this.addButton);
  }

  /** The segments as typed (copies). */
  get segments(): SegmentRow[] {
    return this.rows.map((r) => ({ ...r }));
  }

  set segments(rows: SegmentRow[]) {
    this.rows = rows.map((r) => ({ text: r.text.slice(0, MAX_TEXT), length: r.length }));
    this.problems = [];
    this.render();
  }

  /** A new segment after the last (focused), while there are fewer than MAX_SEGMENTS. */
  add(row: SegmentRow = { text: "", length: "" }): void {
    if (this.rows.length >= MAX_SEGMENTS) return;
    this.rows.push({ ...row });
    this.changed(true);
    this.render();
    this.focus(this.rows.length - 1, "text");
  }

  remove(k: number): void {
    if (this.rows.length <= 1 || !this.rows[k]) return;
    this.rows.splice(k, 1);
    this.changed(true);
    this.render();
    this.focus(Math.min(k, this.rows.length - 1), "remove");
  }

  /** Moves segment k by d (-1 up, +1 down); the focus stays on what moved it. */
  move(k: number, d: number, keep: "up" | "down" | "text" | "length" = d < 0 ? "up" : "down"): void {
    const j = k + d;
    if (!this.rows[k] || !this.rows[j]) return;
    [this.rows[k], this.rows[j]] = [this.rows[j], this.rows[k]];
    this.changed(true);
    this.render();
    this.focus(j, keep);
  }

  /** Marks the rows a check named (aria-invalid, the message under the row); [] clears them. */
  mark(problems: TimelineProblem[]): void {
    this.problems = problems;
    this.render();
  }

  /** structural: rows added, removed or moved (the marks, of the rows before, are dropped). */
  private changed(structural = false): void {
    if (structural) this.problems = [];
    this.onChange();
  }

  private focus(k: number, what: "up" | "down" | "remove" | "text" | "length"): void {
    const row = this.list.children[k] as HTMLElement | undefined;
    // a move button that is disabled now (the row reached an end): the other one, else the prompt
    const other = what === "up" ? "down" : what === "down" ? "up" : "text";
    const el = [what, other, "text"].map((r) => row?.querySelector<HTMLButtonElement>(`[data-role="${r}"]`)).find((b) => b && !b.disabled);
    el?.focus();
  }

  private render(): void {
    const n = this.rows.length;
    this.list.replaceChildren(...this.rows.map((r, k) => this.row(r, k, n)));
    this.addButton.disabled = n >= MAX_SEGMENTS;
    this.addButton.title = n >= MAX_SEGMENTS ? `A timeline holds at most ${MAX_SEGMENTS} segments` : "Add a segment after the last one";
  }

  private row(r: SegmentRow, k: number, n: number): HTMLLIElement {
    const li = document.createElement("li");
    li.className = "tl-seg";
    li.dataset.testid = "segment";
    const mine = this.problems.filter((p) => p.segment === k);
    const num = document.createElement("span");
    num.className = "tl-num";
    num.textContent = String(k + 1);
    num.setAttribute("aria-hidden", "true");
    const text = document.createElement("input");
    text.type = "text";
    text.className = "tl-text";
    text.value = r.text;
    text.maxLength = MAX_TEXT;
    text.spellcheck = false;
    text.dataset.role = "text";
    text.dataset.testid = "segment-text";
    text.placeholder = k === 0 ? "a person walks forward" : "then… e.g. jumps in place";
    text.setAttribute("aria-label", `Segment ${k + 1}: what the figure does`);
    text.addEventListener("input", () => ((this.rows[k].text = text.value), this.changed()));
    const len = document.createElement("input");
    len.type = "text";
    len.inputMode = "decimal";
    len.className = "tl-len";
    len.value = r.length;
    len.maxLength = 20;
    len.dataset.role = "length";
    len.dataset.testid = "segment-seconds";
    len.placeholder = "model decides";
    len.title = "Length in seconds, 0.4 to 9.8; empty: the model decides";
    len.setAttribute("aria-label", `Segment ${k + 1} length in seconds, 0.4 to 9.8 (empty: the model decides)`);
    len.addEventListener("input", () => ((this.rows[k].length = len.value), this.changed()));
    const unit = document.createElement("span");
    unit.className = "tl-unit";
    unit.textContent = "s";
    unit.setAttribute("aria-hidden", "true");
    const button = (role: string, label: string, glyph: string, disabled: boolean, act: () => void): HTMLButtonElement => {
      const b = document.createElement("button");
      b.type = "button";
      b.className = "tl-btn";
      b.dataset.role = role;
      b.dataset.testid = `segment-${role}`;
      b.textContent = glyph;
      b.title = label;
      b.setAttribute("aria-label", label);
      b.disabled = disabled;
      b.addEventListener("click", act);
      return b;
    };
    const up = button("up", `Move segment ${k + 1} up`, "↑", k === 0, () => this.move(k, -1));
    const down = button("down", `Move segment ${k + 1} down`, "↓", k === n - 1, () => this.move(k, 1));
    const rm = button("remove", `Remove segment ${k + 1}`, "×", n <= 1, () => this.remove(k));
    for (const [el, role] of [[text, "text"], [len, "length"]] as const) {
      el.addEventListener("keydown", (e) => {
        if (e.altKey && (e.key === "ArrowUp" || e.key === "ArrowDown")) {
          e.preventDefault();
          this.move(k, e.key === "ArrowUp" ? -1 : 1, role);
        } else if (e.key === "Enter") {
          e.preventDefault();
          this.onGenerate();
        }
      });
    }
    const fields = document.createElement("div");
    fields.className = "tl-fields";
    fields.append(num, text, len, unit, up, down, rm);
    li.append(fields);
    if (mine.length) {
      const msg = document.createElement("p");
      msg.className = "tl-error";
      msg.id = `tl-error-${k}`;
      msg.dataset.testid = "segment-error";
      msg.textContent = mine.map((p) => p.message).join("; ");
      li.append(msg);
      li.dataset.invalid = "true";
      const bad = (el: HTMLInputElement, what: RegExp) => {
        if (!mine.some((p) => what.test(p.message))) return;
        el.setAttribute("aria-invalid", "true");
        el.setAttribute("aria-describedby", msg.id);
      };
      bad(text, /is empty/);
      bad(len, /length/);
      if (!text.hasAttribute("aria-invalid") && !len.hasAttribute("aria-invalid")) text.setAttribute("aria-describedby", msg.id);
    }
    return li;
  }

  /** Focuses the first row a check named (after a failed Generate). */
  focusFirstProblem(): void {
    const k = this.problems.find((p) => p.segment !== null && p.segment < this.rows.length)?.segment;
    if (k === undefined || k === null) return;
    const row = this.list.children[k] as HTMLElement | undefined;
    (row?.querySelector<HTMLElement>('[aria-invalid="true"]') ?? row?.querySelector<HTMLElement>('[data-role="text"]'))?.focus();
  }
}
