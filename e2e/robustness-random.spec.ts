import { test, expect, type ConsoleMessage } from "@playwright/test";
import { openReady, watch } from "./helpers";

// Seeded random prompts through the page: random Unicode, control characters, very long prompts,
// punctuation only, whitespace only, markup. Each one must give a motion or a clear message, with no
// page error, no unhandled rejection and no console error. Reproducible: ROBUST_SEED (default 1),
// ROBUST_PROMPTS (default 500).
const COUNT = Number(process.env.ROBUST_PROMPTS ?? 500);
const SEED = Number(process.env.ROBUST_SEED ?? 1);

function mulberry32(seed: number): () => number {
  let s = seed >>> 0;
  return () => {
    s = (s + 0x6d2b79f5) >>> 0;
    let t = s;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

const PUNCT = "!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~¡¿«»—–…·•‽※§¶";
const CONTROL = [..."\u0000\u0001\u0007\b\t\n\v\f\r\u001b\u007f\u0085\u009f\u00ad\u200b\u200c\u200d\u200e\u200f\u202a\u202e\u2028\u2029\u2066\u2069\ufeff\ufffd\ufff9"];
const WORDS = ["a", "person", "walks", "runs", "left", "right", "jumps", "slowly", "forward", "turns", "waves", "hand"];
// code point ranges: ASCII, Latin/Greek/Cyrillic, CJK, combining marks, emoji, astral planes up to U+10FFFF (surrogates excluded)
const RANGES: [number, number][] = [[0x20, 0x7e], [0xa0, 0x52f], [0x300, 0x36f], [0x4e00, 0x9fff], [0xac00, 0xd7a3], [0x1f300, 0x1faff], [0xe000, 0xf8ff], [0x10000, 0x10ffff]];

function randomPrompt(r: () => number): string {
  const int = (n: number): number => Math.floor(r() * n);
  const pick = <T>(xs: readonly T[]): T => xs[int(xs.length)];
  const unicode = (n: number): string => {
    let s = "";
    for (let k = 0; k < n; k++) {
      const [a, b] = pick(RANGES);
      s += String.fromCodePoint(a + int(b - a + 1));
    }
    return s;
  };
  const repeat = (n: number, f: () => string): string => Array.from({ length: n }, f).join("");
  switch (int(8)) {
    case 0:
      return unicode(1 + int(40));
    case 1:
      return repeat(1 + int(30), () => pick(CONTROL));
    case 2:
      return repeat(1 + int(60), () => PUNCT[int(PUNCT.length)]);
    case 3: // very long: up to the textarea's 5000 characters and beyond
      return repeat(200 + int(1200), () => `${pick(WORDS)} `).slice(0, 1000 + int(5000));
    case 4: // words with control characters and Unicode mixed in
      return repeat(2 + int(12), () => `${pick(WORDS)}${r() < 0.5 ? pick(CONTROL) : unicode(1)}`);
    case 5:
      return repeat(int(8), () => pick([" ", "\t", "\n", "\u00a0", "\u3000", "\u2003"]));
    case 6:
      return pick(["<script>alert(1)</script>", "<img src=x onerror=alert(1)>", "${7*7}{{7*7}}", "\\u0000%00%n%s", "'; DROP TABLE motions; --", "../../etc/passwd", "[CLS] [SEP] [PAD] [UNK] [MASK]", "##ing ##s"]) + unicode(int(4));
    default:
      return unicode(1 + int(3000)); // long random Unicode
  }
}

test(`${COUNT} random prompts (seed ${SEED}): a motion or a clear message each, no errors`, async ({ page }) => {
  test.setTimeout(120_000 + COUNT * 4_000);
  const w = watch(page);
  const consoleErrors: string[] = [];
  page.on("console", (m: ConsoleMessage) => {
    // the browser's own favicon request is not the app's (the app ships no favicon)
    if (m.type() === "error" && !m.location().url.endsWith("/favicon.ico")) consoleErrors.push(`${m.text()} (${m.location().url})`);
  });
  await openReady(page);
  await page.getByTestId("length").selectOption("2"); // 10 codes: the text path is what is under test
  // a fixed camera: the follow camera eases towards each new motion's root for about a second, a
  // redraw per frame (software WebGL here) that would hold up the next prompt
  await page.getByTestId("follow").uncheck();
  const r = mulberry32(SEED);
  const outcomes = { motion: 0, message: 0 };
  const messages = new Map<string, number>(); // message (seed/prompt-specific parts kept) -> count
  for (let k = 0; k < COUNT; k++) {
    const prompt = randomPrompt(r);
    const where = `prompt ${k} (seed ${SEED}) ${JSON.stringify(prompt.slice(0, 80))}${prompt.length > 80 ? `… (${prompt.length} chars)` : ""}`;
    await page.getByTestId("prompt").fill(prompt);
    await page.evaluate(() => {
      window.__attt2m.last = null;
      document.querySelector<HTMLElement>('[data-testid="status"]')!.dataset.kind = "test-pending";
    });
    await page.getByTestId("generate").click();
    await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 60_000, polling: 20 });
    const got = await page.evaluate(() => {
      // playback starts with each result; paused at once, so that the page's render loop (software
      // WebGL here) does not hold up the next prompt's typing and click
      const play = document.querySelector('[data-testid="play"]');
      if (play?.getAttribute("aria-label") === "Pause") (play as HTMLElement).click();
      const l = window.__attt2m.last;
      const status = document.querySelector('[data-testid="status"]')!.textContent ?? "";
      return l ? { tokens: l.tokens.length, frames: l.joints.length, finite: l.joints.every((f) => f.every((j) => j.every(Number.isFinite))), status } : { tokens: -1, frames: 0, finite: false, status };
    });
    if (got.tokens >= 0) {
      expect(got.tokens, where).toBeGreaterThan(0);
      expect(got.frames, where).toBe(4 * got.tokens);
      expect(got.finite, `${where}: joints not finite`).toBe(true);
      expect(got.status, where).toMatch(/^Generated /);
      outcomes.motion++;
    } else {
      // a clear message: says what went wrong and what to do, no JS internals
      expect(got.status, where).toMatch(/^(Type a prompt first|Could not generate: )/);
      expect(got.status, where).not.toMatch(/undefined|\[object|TypeError|RangeError|NaN/);
      outcomes.message++;
      messages.set(got.status, (messages.get(got.status) ?? 0) + 1);
    }
    expect(w.errors, where).toEqual([]);
    expect(consoleErrors, where).toEqual([]);
  }
  console.log(`robustness-random: ${COUNT} prompts, ${outcomes.motion} motions, ${outcomes.message} messages:`);
  for (const [m, n] of messages) console.log(`  ${n} × ${m}`);
  expect(outcomes.motion + outcomes.message).toBe(COUNT);
});
