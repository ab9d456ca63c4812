// Word-swap suggestions (left <-> right, walk <-> run, ...) and the word diff that highlights
// what differs between compared prompts.

const PAIRS: [string, string][] = [
  ["left", "right"],
  ["walk", "run"],
  ["walks", "runs"],
  ["walking", "running"],
  ["walked", "ran"],
  ["forward", "backward"],
  ["forwards", "backwards"],
  ["clockwise", "counterclockwise"],
  ["slowly", "quickly"],
];

const SWAP = new Map<string, string>();
for (const [a, b] of PAIRS) {
  SWAP.set(a, b);
  SWAP.set(b, a);
}
SWAP.set("anticlockwise", "clockwise");
SWAP.set("counter-clockwise", "clockwise");

export interface Swap {
  from: string; // as typed
  to: string;
  index: number; // character offset of `from` in the prompt
}

const WORD = /[\p{L}\p{N}]+(?:-[\p{L}\p{N}]+)*/gu;

function matchCase(model: string, word: string): string {
  if (model.toUpperCase() === model && model.length > 1) return word.toUpperCase();
  if (model[0] !== model[0].toLowerCase()) return word[0].toUpperCase() + word.slice(1);
  return word;
}

/** Every swappable word of the prompt, in order. */
export function findSwaps(prompt: string): Swap[] {
  const out: Swap[] = [];
  for (const m of prompt.matchAll(WORD)) {
    const to = SWAP.get(m[0].toLowerCase());
    if (to) out.push({ from: m[0], to: matchCase(m[0], to), index: m.index ?? 0 });
  }
  return out;
}

/** The prompt with one swap applied (or all swaps of the same word pair when `all`). */
export function applySwap(prompt: string, s: Swap): string {
  return prompt.slice(0, s.index) + s.to + prompt.slice(s.index + s.from.length);
}

export interface DiffPart {
  text: string;
  changed: boolean;
}

/** Splits `other` into words and separators, marking the words not in the LCS with `base`. */
export function diffWords(base: string, other: string): DiffPart[] {
  const tok = (s: string): string[] => s.split(/(\s+|[^\p{L}\p{N}\s-]+)/u).filter((x) => x.length > 0);
  const isWord = (s: string): boolean => /[\p{L}\p{N}]/u.test(s);
  const a = tok(base).filter(isWord).map((w) => w.toLowerCase());
  const bAll = tok(other);
  const b = bAll.filter(isWord).map((w) => w.toLowerCase());
  // LCS table
  const L = Array.from({ length: a.length + 1 }, () => new Array<number>(b.length + 1).fill(0));
  for (let i = a.length - 1; i >= 0; i--) for (let j = b.length - 1; j >= 0; j--) L[i][j] = a[i] === b[j] ? L[i + 1][j + 1] + 1 : Math.max(L[i + 1][j], L[i][j + 1]);
  const keep = new Set<number>();
  for (let i = 0, j = 0; i < a.length && j < b.length; ) {
    if (a[i] === b[j]) {
      keep.add(j);
      i++;
      j++;
    } else if (L[i + 1][j] >= L[i][j + 1]) i++;
    else j++;
  }
  let wi = 0;
  return bAll.map((text) => {
    if (!isWord(text)) return { text, changed: false };
    return { text, changed: !keep.has(wi++) };
  });
}
