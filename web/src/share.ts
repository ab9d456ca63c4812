// The page URL holds the prompt(s), seed, length and view: ?p=...&p=...&seed=7&len=4&view=compare
// Opening such a URL regenerates the same motion (same prompt + seed -> same tokens).

export type View = "single" | "compare";

export interface ShareState {
  prompts: string[]; // [0] = main prompt; compare view: 2-4
  seed: number;
  length: string; // "auto" or seconds
  view: View;
}

export const MAX_PROMPT_CHARS = 5000;

export function readShare(search: string): Partial<ShareState> {
  const q = new URLSearchParams(search);
  const out: Partial<ShareState> = {};
  const prompts = q.getAll("p").map((p) => p.slice(0, MAX_PROMPT_CHARS)).slice(0, 4);
  if (prompts.length) out.prompts = prompts;
  const seed = q.get("seed");
  if (seed !== null && /^-?\d{1,15}$/.test(seed)) out.seed = Number(seed);
  const len = q.get("len");
  if (len !== null && (len === "auto" || /^\d+(\.\d+)?$/.test(len))) out.length = len;
  const view = q.get("view");
  if (view === "single" || view === "compare") out.view = view;
  return out;
}

export function writeShare(s: ShareState): string {
  const q = new URLSearchParams();
  const prompts = s.view === "compare" ? s.prompts : s.prompts.slice(0, 1);
  for (const p of prompts) q.append("p", p);
  q.set("seed", String(s.seed));
  if (s.length !== "auto") q.set("len", s.length);
  q.set("view", s.view);
  return `?${q.toString()}`;
}
