import { test, expect } from "@playwright/test";
import { generate, golden, openReady, watch } from "./helpers";

test("type -> generate -> the skeleton plays (canvas changes between frames)", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const last = await generate(page, "a person walks forward and then turns around", 3);
  expect(last.tokens.length).toBeGreaterThan(0);
  expect(last.joints.length).toBe(4 * last.tokens.length);
  expect(last.joints[0].length).toBe(22);
  const canvas = page.getByTestId("player");
  await expect(page.getByTestId("play")).toHaveAttribute("aria-label", "Pause"); // playing
  const a = await canvas.screenshot();
  await page.waitForTimeout(700);
  const b = await canvas.screenshot();
  expect(Buffer.compare(a, b), "two frames of playback look identical").not.toBe(0);
  expect(w.errors).toEqual([]);
});

test("same seed twice gives the same tokens, equal to golden.json", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const g = await golden(page);
  const cases = g.cases.slice(0, 4);
  for (const c of cases) {
    const r1 = await generate(page, c.text, c.seed);
    expect(r1.tokens, `tokens for "${c.text}" seed ${c.seed}`).toEqual(c.tokens);
    expect(r1.joints.length).toBe(c.frames);
    c.joints_sample.frames.forEach((f, k) => {
      const want = c.joints_sample.values[k].flat();
      const got = r1.joints[f].flat();
      const d = Math.max(...got.map((v, i) => Math.abs(v - want[i])));
      expect(d, `joints of frame ${f}`).toBeLessThan(2e-3);
    });
  }
  const again = await generate(page, cases[0].text, cases[0].seed);
  expect(again.tokens).toEqual(cases[0].tokens);
  expect(w.errors).toEqual([]);
});

test("a newer request supersedes the one in flight", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("prompt").fill("a person jumps up and down");
  await page.getByTestId("seed").fill("11");
  await page.getByTestId("generate").click();
  await page.getByTestId("prompt").fill("a person runs in a circle");
  await page.getByTestId("seed").fill("12");
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null);
  const last = await page.evaluate(() => window.__attt2m.last!);
  expect(last.text).toBe("a person runs in a circle");
  expect(last.seed).toBe(12);
  expect(w.errors).toEqual([]);
});

test("new sample changes the seed; playback controls and keyboard work", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const first = await generate(page, "a person jumps up and down", 1);
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("new-sample").click();
  await page.waitForFunction(() => window.__attt2m.last !== null);
  const second = await page.evaluate(() => window.__attt2m.last!);
  expect(second.seed).not.toBe(first.seed);
  expect(await page.getByTestId("seed").inputValue()).toBe(String(second.seed));
  await page.locator("body").click({ position: { x: 5, y: 5 } });
  await page.keyboard.press(" ");
  await expect(page.getByTestId("play")).toHaveAttribute("aria-label", "Play");
  await page.keyboard.press("Home");
  await expect(page.getByTestId("scrub")).toHaveValue("0");
  await page.keyboard.press("ArrowRight");
  await expect(page.getByTestId("scrub")).toHaveValue("1");
  await page.keyboard.press("]");
  await expect(page.getByTestId("speed")).toHaveValue("1.5");
  await page.keyboard.press("l");
  await expect(page.getByTestId("loop")).not.toBeChecked();
  await page.getByTestId("scrub").fill("5");
  await expect(page.getByTestId("time")).toContainText("0.25");
  expect(w.errors).toEqual([]);
});
