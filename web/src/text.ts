// Prompt -> MiniLM word-piece ids (docs/contract.md "Text features") and word pieces -> words
// for the heatmap: a piece starting with "##" continues the previous word; [CLS]/[SEP] belong to
// no word (the rule that reproduces Python's word_ids()).
import { Tokenizer } from "@huggingface/tokenizers";

export interface TextSpec {
  max_tokens: number;
  cls_id: number;
  sep_id: number;
  unk_id: number;
}

export interface Encoded {
  ids: number[]; // [CLS] pieces... [SEP], at most max_tokens
  pieces: string[]; // the word pieces (ids 1..L-2), N >= 0
  truncated: boolean; // the prompt had more than max_tokens - 2 pieces
}

export interface Word {
  text: string; // the word as typed in the prompt where it can be found, else as tokenised
  pieces: number[]; // indices into Encoded.pieces
}

export class PromptTokenizer {
  private readonly tok: Tokenizer;

  constructor(tokenizerJson: object, tokenizerConfig: object, private readonly spec: TextSpec) {
    this.tok = new Tokenizer(tokenizerJson, tokenizerConfig);
  }

  encode(prompt: string): Encoded {
    const e = this.tok.encode(prompt, { add_special_tokens: false });
    const keep = this.spec.max_tokens - 2;
    const ids = e.ids.slice(0, keep);
    return {
      ids: [this.spec.cls_id, ...ids, this.spec.sep_id],
      pieces: e.tokens.slice(0, keep),
      truncated: e.ids.length > keep,
    };
  }
}

/** Groups word pieces into words (pieces starting with "##" continue the previous word). */
export function piecesToWords(pieces: readonly string[]): Word[] {
  const words: Word[] = [];
  pieces.forEach((p, k) => {
    const last = words[words.length - 1];
    if (p.startsWith("##") && last) {
      last.text += p.slice(2);
      last.pieces.push(k);
    } else {
      words.push({ text: p, pieces: [k] });
    }
  });
  return words;
}

/** What the tokenizer's normaliser does to one character: lowercase, strip accents. */
function fold(s: string): string {
  return s.normalize("NFD").replace(/\p{Mn}/gu, "").toLowerCase();
}

/**
 * Words as typed: each tokenised word is looked up, in order, in the prompt (folded the same way
 * the tokenizer folds it) and shown with the prompt's own spelling; an [UNK] word takes the
 * non-space text that the tokenizer could not read (e.g. an emoji).
 */
export function wordsAsTyped(prompt: string, words: readonly Word[]): Word[] {
  // Fold char by char so indices into `folded` map back to the prompt.
  const chars = Array.from(prompt);
  const folded: string[] = [];
  const start: number[] = []; // folded index -> prompt char index
  chars.forEach((ch, i) => {
    for (const f of Array.from(fold(ch))) {
      folded.push(f);
      start.push(i);
    }
  });
  const flat = folded.join("");
  const offsets: number[] = []; // folded string (UTF-16) offset of every folded char
  let acc = 0;
  for (const f of folded) {
    offsets.push(acc);
    acc += f.length;
  }
  const toFoldedIndex = (utf16: number): number => offsets.indexOf(utf16);

  let cursor = 0; // folded char index
  const out: Word[] = [];
  const pending: number[] = []; // [UNK] words waiting for the next match to bound them
  const fillUnk = (endChar: number): void => {
    const gap = chars.slice(start[cursor] ?? chars.length, endChar).join("");
    const parts = gap.split(/\s+/).filter((s) => s.length > 0);
    pending.forEach((w, k) => {
      out[w].text = parts[k] ?? out[w].text;
    });
    pending.length = 0;
  };
  for (const w of words) {
    if (w.text === "[UNK]") {
      pending.push(out.length);
      out.push({ text: w.text, pieces: [...w.pieces] });
      continue;
    }
    const at = flat.indexOf(w.text, offsets[cursor] ?? flat.length);
    const fi = at < 0 ? -1 : toFoldedIndex(at);
    if (fi < 0) {
      out.push({ text: w.text, pieces: [...w.pieces] });
      continue;
    }
    const endFi = toFoldedIndex(at + w.text.length);
    const endChar = endFi < 0 ? chars.length : start[endFi];
    if (pending.length) fillUnk(start[fi]);
    out.push({ text: chars.slice(start[fi], endChar).join(""), pieces: [...w.pieces] });
    cursor = endFi < 0 ? folded.length : endFi;
  }
  if (pending.length) fillUnk(chars.length);
  return out;
}

/** The prompt's words for the vocabulary check: runs of Unicode letters, lowercased (the twin of
 * attt2m.data.vocabulary.words). */
export function promptWords(text: string): string[] {
  return (text.match(/\p{L}+/gu) ?? []).map((w) => w.toLowerCase());
}

/** What to tell a person about the prompt's words (the twin of attt2m.data.vocabulary.note), or
 * null when the model knows them all, or when the manifest lists no vocabulary. */
export function vocabularyNote(prompt: string, vocabulary: readonly string[] | undefined): { text: string; unseen: string[] } | null {
  if (!vocabulary) return null;
  const known = new Set(vocabulary);
  const words = promptWords(prompt);
  const unseen = [...new Set(words.filter((w) => !known.has(w)))];
  if (!unseen.length) return null;
  if (!words.some((w) => known.has(w))) return { text: "no word of this prompt is one the model was trained on (English motion captions): it will guess", unseen };
  const q = unseen.map((w) => `'${w}'`);
  return { text: `the model has not seen ${q.length === 1 ? q[0] : `${q.slice(0, -1).join(", ")} or ${q[q.length - 1]}`}; it will guess`, unseen };
}
