// The page URL holds the prompt(s), seed, length, view and guidance: ?p=...&p=...&seed=7&len=4&view=compare
// (view=samples: one prompt, its samples with seeds seed..seed+3)
// (&guide=0 when guidance is switched off; &show=skeleton or &show=both: what the players draw,
// absent = the body; &variety=0.85: the sampling temperature, absent = the manifest's)
// Opening such a URL regenerates the same motion (same prompt + seed + variety -> same tokens).
// A timeline of prompts (view=timeline): one seg=LENGTH:PROMPT per segment, in order, LENGTH the
// seconds as typed or "auto" (the model decides): ?view=timeline&seg=auto:walks&seg=2:jumps&seed=3

export type View = "single" | "compare" | "samples" | "timeline";
/** What the players draw: the mannequin, the stick skeleton, or the skeleton in a see-through body. */
export type Show = "body" | "skeleton" | "both";
export const SHOWS: readonly Show[] = ["body", "skeleton", "both"];

/** The variety control's range (the sampling temperature): lower = closer to the most likely motion. */
export const VARIETY_MIN = 0.3;
export const VARIETY_MAX = 1.3;

export interface ShareState {
  prompts: string[]; // [0] = main prompt; compare view: 2-4
  seed: number;
  length: string; // "auto" or seconds
  view: View;
  guided?: boolean; // classifier-free guidance on (the manifest's scale) or off; absent = on
  show?: Show; // absent = body
  variety?: number; // the sampling temperature; absent = the manifest's
  segments?: { text: string; length: string }[]; // the timeline view's segments, lengths as typed ("" = the model decides)
}

/** What a link gave; `problems`: one sentence per value it could not use (the rest still loads). */
export type ShareRead = Partial<ShareState> & { problems?: string[] };

export const MAX_PROMPT_CHARS = 5000;
/** Segments a link may hold: more than a timeline takes (8), so that the app names the extra ones. */
export const MAX_LINK_SEGMENTS = 16;

/** A variety as the URL spells it: a plain decimal in [VARIETY_MIN, VARIETY_MAX], else null. */
export function parseVariety(s: string): number | null {
  if (s.length > 12 || !/^\d*\.?\d+$/.test(s)) return null;
  const v = Number(s);
  return v >= VARIETY_MIN && v <= VARIETY_MAX ? v : null;
}

export function readShare(search: string): ShareRead {
  const q = new URLSearchParams(search);
  const out: ShareRead = {};
  const prompts = q.getAll("p").map((p) => p.slice(0, MAX_PROMPT_CHARS)).slice(0, 4);
  if (prompts.length) out.prompts = prompts;
  const seed = q.get("seed");
  if (seed !== null && /^-?\d{1,15}$/.test(seed)) out.seed = Number(seed);
  const len = q.get("len");
  if (len !== null && (len === "auto" || /^\d+(\.\d+)?$/.test(len))) out.length = len;
  const view = q.get("view");
  if (view === "single" || view === "compare" || view === "samples" || view === "timeline") out.view = view;
  const guide = q.get("guide");
  if (guide === "0" || guide === "1") out.guided = guide === "1";
  const show = q.get("show");
  if (show !== null && (SHOWS as readonly string[]).includes(show)) out.show = show as Show;
  const problems: string[] = [];
  const variety = q.get("variety");
  if (variety !== null) {
    const v = parseVariety(variety);
    if (v !== null) out.variety = v;
    else problems.push(`the link's variety “${variety.slice(0, 20)}” is not a number from ${VARIETY_MIN} to ${VARIETY_MAX}: the default variety is used`);
  }
  const segs = q.getAll("seg");
  if (segs.length) {
    out.segments = segs.slice(0, MAX_LINK_SEGMENTS).map((v, k) => {
      const at = v.indexOf(":");
      if (at < 0) {
        problems.push(`the link's segment ${k + 1} “${v.slice(0, 20)}” has no length (seg=SECONDS:PROMPT or seg=auto:PROMPT): the model decides its length`);
        return { text: v.slice(0, MAX_PROMPT_CHARS), length: "" };
      }
      const len = v.slice(0, at).trim();
      return { text: v.slice(at + 1).slice(0, MAX_PROMPT_CHARS), length: len === "auto" ? "" : len.slice(0, 20) };
    });
    if (segs.length > MAX_LINK_SEGMENTS) problems.push(`the link holds ${segs.length} segments: the first ${MAX_LINK_SEGMENTS} are shown`);
  }
  if (problems.length) out.problems = problems;
  return out;
}

/** defaults.variety: the manifest's temperature, left out of the link (as are the other defaults). */
export function writeShare(s: ShareState, defaults: { variety?: number } = {}): string {
  const q = new URLSearchParams();
  if (s.view === "timeline" && s.segments) {
    for (const g of s.segments) q.append("seg", `${g.length.trim() === "" ? "auto" : g.length.trim()}:${g.text}`);
  } else {
    const prompts = s.view === "compare" ? s.prompts : s.prompts.slice(0, 1);
    for (const p of prompts) q.append("p", p);
  }
  q.set("seed", String(s.seed));
  if (s.length !== "auto" && s.view !== "timeline") q.set("len", s.length);
  q.set("view", s.view);
  if (s.guided === false) q.set("guide", "0");
  if (s.show && s.show !== "body") q.set("show", s.show);
  if (s.variety !== undefined && s.variety !== defaults.variety) q.set("variety", String(s.variety));
  return `?${q.toString()}`;
}

/** The URL's query with only `show` changed (the switch works before and without a motion). */
export function withShow(search: string, show: Show): string {
  const q = new URLSearchParams(search);
  if (show === "body") q.delete("show");
  else q.set("show", show);
  const s = q.toString();
  return s ? `?${s}` : "";
}
