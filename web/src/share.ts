// The page URL holds the prompt(s), seed, length, view and guidance: ?p=...&p=...&seed=7&len=4&view=compare
// (view=samples: one prompt, its samples with seeds seed..seed+3)
// (&guide=0 when guidance is switched off)
// Opening such a URL regenerates the same motion (same prompt + seed -> same tokens).

export type View = "single" | "compare" | "samples";

export interface ShareState {
  prompts: string[]; // [0] = main prompt; compare view: 2-4
  seed: number;
  length: string; // "auto" or seconds
  view: View;
  guided?: boolean; // classifier-free guidance on (the manifest's scale) or off; absent = on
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
  if (view === "single" || view === "compare" || view === "samples") out.view = view;
  const guide = q.get("guide");
  if (guide === "0" || guide === "1") out.guided = guide === "1";
  return out;
}

export function writeShare(s: ShareState): string {
  const q = new URLSearchParams();
  const prompts = s.view === "compare" ? s.prompts : s.prompts.slice(0, 1);
  for (const p of prompts) q.append("p", p);
  q.set("seed", String(s.seed));
  if (s.length !== "auto") q.set("len", s.length);
  q.set("view", s.view);
  if (s.guided === false) q.set("guide", "0");
  return `?${q.toString()}`;
}
