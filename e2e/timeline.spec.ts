// The timeline view (issue #25 item 3): a three-segment timeline built in the panel gives Python's
// tokens (web/test/fixtures/timeline.json, make_timeline_fixture.py), streams segment by segment
// (playback starts with the first), the scrub bar shows the segments, the heatmap follows the
// segment under the playhead, the URL holds the timeline, the JSON / BVH hold the whole motion,
// and bad input names its segment and keeps the others as typed.
import { expect, test, type Page } from "@playwright/test";
import { readFileSync } from "node:fs";
import { openReady, watch } from "./helpers";

const fx = JSON.parse(readFileSync(new URL("../web/test/fixtures/timeline.json", import.meta.url), "utf8"));
const c = fx.model.cases[0] as { seed: number; segments: { text: string; seconds: number | null; codes: number[]; start_frame: number; end_frame: number; residual_codes?: number[][] }[]; tokens: number[]; frames: number };
const layered = c.segments[0].residual_codes !== undefined; // a model with a residual generator: every layer's codes too

interface Segment {
  text: string;
  seconds: number | null;
  tokens: number[];
  start_frame: number;
  end_frame: number;
  ms: number;
}
interface TimelineLast {
  text: string;
  seed: number;
  tokens: number[];
  joints: number[][][];
  segments: Segment[];
}

const rows = (page: Page) => page.getByTestId("segment");

/** Types the panel's segments (adding rows as needed), as a person would. */
async function typeTimeline(page: Page, segs: { text: string; length: string }[]): Promise<void> {
  while ((await rows(page).count()) > segs.length) await rows(page).last().getByTestId("segment-remove").click();
  for (const [k, s] of segs.entries()) {
    if ((await rows(page).count()) <= k) await page.getByTestId("segment-add").click();
    await rows(page).nth(k).getByTestId("segment-text").fill(s.text);
    await rows(page).nth(k).getByTestId("segment-seconds").fill(s.length);
  }
}

async function generateTimeline(page: Page): Promise<TimelineLast> {
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000 });
  const last = (await page.evaluate(() => window.__attt2m.last)) as unknown as TimelineLast | null;
  if (!last) throw new Error(`the timeline failed: ${await page.getByTestId("status").textContent()}`);
  return last;
}

const asTyped = (segs: typeof c.segments) => segs.map((s) => ({ text: s.text, length: s.seconds === null ? "" : String(s.seconds) }));

test("a three-segment timeline: Python's tokens, streamed, the scrub bar, the heatmap, the link, the downloads", async ({ page, context }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("tab-timeline").click();
  await expect(page.getByTestId("timeline-panel")).toBeVisible();
  await expect(page.getByTestId("prompt")).toBeHidden();
  await expect(page.getByTestId("swap").first()).toBeHidden(); // word swap is of a single prompt
  // built with the panel: reorder and remove on the way
  await typeTimeline(page, [{ text: c.segments[1].text, length: "2" }, { text: c.segments[0].text, length: "" }, { text: "something to remove", length: "" }, { text: c.segments[2].text, length: "" }]);
  await rows(page).nth(1).getByTestId("segment-up").click();
  await expect(rows(page).nth(0).getByTestId("segment-text")).toHaveValue(c.segments[0].text);
  await expect(rows(page).nth(0).getByTestId("segment-down")).toBeFocused(); // the focus moved with it (up is disabled now)
  // the keyboard: Alt+↓ in a prompt moves its segment, the focus stays in the prompt
  await rows(page).nth(2).getByTestId("segment-text").press("Alt+ArrowDown");
  await expect(rows(page).nth(3).getByTestId("segment-text")).toHaveValue("something to remove");
  await expect(rows(page).nth(3).getByTestId("segment-text")).toBeFocused();
  await page.keyboard.press("Alt+ArrowUp");
  await expect(rows(page).nth(2).getByTestId("segment-text")).toHaveValue("something to remove");
  await rows(page).nth(2).getByTestId("segment-remove").click();
  await rows(page).nth(1).getByTestId("segment-seconds").fill("2.0");
  await page.getByTestId("seed").fill(String(c.seed));
  // every control of the panel is at least 24 x 24 px
  for (const b of await page.getByTestId("timeline-panel").locator("button, input").all()) {
    const box = (await b.boundingBox())!;
    expect(Math.min(box.width, box.height), await b.getAttribute("aria-label") ?? "").toBeGreaterThanOrEqual(24);
  }

  const last = await generateTimeline(page);
  expect(last.segments.map((s) => s.tokens), "each segment's tokens are Python's (web/test/fixtures/timeline.json)").toEqual(c.segments.map((s) => s.codes));
  expect(last.tokens).toEqual(c.tokens);
  expect(last.segments.map((s) => [s.start_frame, s.end_frame])).toEqual(c.segments.map((s) => [s.start_frame, s.end_frame]));
  expect(last.joints.length).toBe(c.frames);
  // streamed: one arrival per segment, playback already running after the first
  const arrivals = await page.evaluate(() => (window.__attt2m as unknown as { arrivals: { index: number; ms: number; frames: number; playing: boolean }[] }).arrivals);
  expect(arrivals.map((a) => [a.index, a.frames])).toEqual(c.segments.map((s, k) => [k, s.end_frame]));
  expect(arrivals[0].playing, "playback starts with the first segment").toBe(true);
  expect(arrivals[0].ms).toBeLessThan(arrivals[2].ms);

  // the scrub bar: the segments with their prompts, at their frames
  const marks = page.getByTestId("segment-mark");
  await expect(marks).toHaveCount(3);
  for (const [k, s] of c.segments.entries()) {
    await expect(marks.nth(k)).toContainText(s.text);
    expect([await marks.nth(k).getAttribute("data-start"), await marks.nth(k).getAttribute("data-end")]).toEqual([String(s.start_frame), String(s.end_frame)]);
  }
  // the heatmap follows the segment under the playhead: segment 2's words against its 10 codes
  await page.getByTestId("play").click(); // pause
  await marks.nth(1).click();
  await expect(marks.nth(1)).toHaveAttribute("aria-current", "true");
  await expect(page.getByTestId("heatmap-row")).toHaveCount(3);
  expect(await page.getByTestId("heatmap-row").evaluateAll((els) => els.map((e) => e.getAttribute("data-word")))).toEqual(["jumps", "in", "place"]);
  expect(await page.getByTestId("heatmap-row").first().locator(".hm-cell").count()).toBe(c.segments[1].codes.length);
  await marks.nth(0).click();
  await expect(page.getByTestId("heatmap-row")).toHaveCount(4); // a person walks forward

  // the JSON and the BVH: the whole motion, and its segments
  const [dj] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-json").click()]);
  const json = JSON.parse(readFileSync((await dj.path())!, "utf8"));
  expect(Object.keys(json)).toEqual(["text", "seed", "fps", "tokens", ...(layered ? ["residual_codes"] : []), "frames", "skeleton", "backend", "sampling", "segments", "joints"]);
  expect(json.text).toBe(c.segments[0].text);
  expect(json.tokens).toEqual(c.tokens);
  if (layered) expect(json.residual_codes).toEqual(c.segments.flatMap((s) => s.residual_codes!));
  expect(json.frames).toBe(c.frames);
  expect(json.joints.length).toBe(c.frames);
  expect(json.segments).toEqual(c.segments.map((s) => ({ text: s.text, seconds: s.seconds, start_frame: s.start_frame, end_frame: s.end_frame, tokens: s.codes, ...(layered ? { residual_codes: s.residual_codes } : {}) })));
  const [db] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-bvh").click()]);
  expect(readFileSync((await db.path())!, "utf8")).toContain(`Frames: ${c.frames}`);

  // the link holds the whole timeline: opened elsewhere, the same segments and tokens
  const url = new URL(page.url());
  expect(url.searchParams.get("view")).toBe("timeline");
  expect(url.searchParams.getAll("seg")).toEqual(["auto:a person walks forward", "2.0:jumps in place", "auto:waves the right hand"]);
  const other = await context.newPage();
  const w2 = watch(other);
  await other.goto(url.pathname + url.search);
  await other.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 120_000 });
  const again = (await other.evaluate(() => window.__attt2m.last)) as unknown as TimelineLast;
  expect(again.segments.map((s) => s.tokens)).toEqual(c.segments.map((s) => s.codes));
  expect(await other.getByTestId("segment-text").evaluateAll((els) => els.map((e) => (e as HTMLInputElement).value))).toEqual(c.segments.map((s) => s.text));
  expect(await other.getByTestId("segment-seconds").evaluateAll((els) => els.map((e) => (e as HTMLInputElement).value))).toEqual(["", "2.0", ""]);

  // the single prompt is as it was: its word swap still works
  await page.getByTestId("tab-single").click();
  await page.getByTestId("prompt").fill("a person waves with the left hand");
  await page.getByTestId("swap").first().click();
  await page.waitForFunction(() => window.__attt2m.results.length === 2, null, { timeout: 120_000 });
  expect(await page.evaluate(() => window.__attt2m.results.map((r) => r.text))).toEqual(["a person waves with the left hand", "a person waves with the right hand"]);
  await expect(page.getByTestId("segment-bar")).toBeHidden();
  expect([...w.errors, ...w2.errors]).toEqual([]);
});

test("bad input names its segment and keeps the others as typed; a link's bad values too", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("tab-timeline").click();
  const typed = [{ text: "a person walks forward", length: "" }, { text: "jumps in place", length: "12" }, { text: "waves the right hand", length: "" }];
  await typeTimeline(page, typed);
  await page.getByTestId("generate").click();
  const status = page.getByTestId("status");
  await expect(status).toHaveAttribute("data-kind", "error");
  await expect(status).toContainText("segment 2 (“jumps in place”): length 12 s is outside 0.4-9.8 s");
  await expect(rows(page).nth(1).getByTestId("segment-error")).toContainText("outside 0.4-9.8 s");
  await expect(rows(page).nth(1).getByTestId("segment-seconds")).toHaveAttribute("aria-invalid", "true");
  await expect(rows(page).nth(1).getByTestId("segment-seconds")).toBeFocused();
  await expect(rows(page).nth(0).getByTestId("segment-error")).toHaveCount(0);
  const values = async () => Promise.all([0, 1, 2].map(async (k) => ({ text: await rows(page).nth(k).getByTestId("segment-text").inputValue(), length: await rows(page).nth(k).getByTestId("segment-seconds").inputValue() })));
  expect(await values()).toEqual(typed);
  expect(await page.evaluate(() => window.__attt2m.last)).toBeNull();

  // an empty segment, and a length that is not a number, named together
  await rows(page).nth(2).getByTestId("segment-text").fill("   ");
  await rows(page).nth(1).getByTestId("segment-seconds").fill("two");
  await page.getByTestId("generate").click();
  await expect(status).toContainText("segment 2 (“jumps in place”): length “two” is not a number of seconds");
  await expect(status).toContainText("segment 3 is empty");
  expect((await values())[0]).toEqual(typed[0]);

  // fixed: it generates; the add button stops at 8 segments
  await rows(page).nth(1).getByTestId("segment-seconds").fill("1.5");
  await rows(page).nth(2).getByTestId("segment-text").fill("waves the right hand");
  const last = await generateTimeline(page);
  expect(last.segments[1].tokens.length).toBe(8); // 1.5 s = 7.5 codes -> 8
  for (let k = 3; k < 8; k++) await page.getByTestId("segment-add").click();
  await expect(rows(page)).toHaveCount(8);
  await expect(page.getByTestId("segment-add")).toBeDisabled();

  // a link with 9 segments and a bad length: all shown as they are, the problems named
  const segs = [...Array.from({ length: 8 }, (_, k) => `seg=auto:step ${k + 1}`), "seg=0.1:too short"];
  await page.goto(`/?view=timeline&seed=1&${segs.join("&")}`);
  await page.waitForFunction(() => document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000 });
  await expect(status).toContainText("9 segments: a timeline holds at most 8");
  await expect(status).toContainText("segment 9 (“too short”): length 0.1 s is outside 0.4-9.8 s");
  await expect(rows(page)).toHaveCount(9);
  expect(await rows(page).nth(8).getByTestId("segment-text").inputValue()).toBe("too short");
  expect(await rows(page).nth(8).getByTestId("segment-seconds").inputValue()).toBe("0.1");
  await rows(page).nth(8).getByTestId("segment-remove").click();
  const fixed = await generateTimeline(page);
  expect(fixed.segments.length).toBe(8);
  expect(w.errors).toEqual([]);
});

test("golden.json's timelines: the same tokens through a link", async ({ page }) => {
  const res = await page.request.get("/models/golden.json");
  const golden = (await res.json()) as { timelines?: { seed: number; segments: { text: string; seconds: number | null; tokens: number[] }[] }[] };
  test.skip(!golden.timelines?.length, "golden.json has no timelines yet (python/attt2m/export/golden.py TIMELINES)");
  const w = watch(page);
  for (const t of golden.timelines!) {
    const q = new URLSearchParams({ view: "timeline", seed: String(t.seed) });
    for (const s of t.segments) q.append("seg", `${s.seconds === null ? "auto" : s.seconds}:${s.text}`);
    await openReady(page, `/?${q}`);
    await page.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 120_000 });
    const last = (await page.evaluate(() => window.__attt2m.last)) as unknown as TimelineLast;
    expect(last.segments.map((s) => s.tokens), `golden timeline, seed ${t.seed}`).toEqual(t.segments.map((s) => s.tokens));
  }
  expect(w.errors).toEqual([]);
});
