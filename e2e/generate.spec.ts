import { test, expect } from "@playwright/test";
import { generate, golden, openReady, watch } from "./helpers";

test("type -> generate -> the skeleton plays (canvas changes between frames)", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("length").selectOption("4"); // long enough to see it move, whatever the model
  const last = await generate(page, "a person walks forward and then turns around", 3);
  expect(last.tokens.length).toBe(20);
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

test("the page keeps rendering while a motion is generated (inference is off the main thread)", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await generate(page, "a person walks in a circle", 4); // something is playing
  await page.getByTestId("prompt").fill("a person jumps forward three times then sits down");
  await page.getByTestId("length").selectOption("9.8"); // 49 steps
  await page.getByTestId("play").click(); // paused, camera not following: a still scene is not redrawn
  await expect(page.getByTestId("play")).toHaveAttribute("aria-label", "Play");
  await page.getByTestId("follow").uncheck();
  await page.waitForFunction(async () => {
    const a = window.__attt2m.renders();
    await new Promise((r) => setTimeout(r, 300));
    return window.__attt2m.renders() === a;
  });
  // main-thread load (long tasks) and animation frames over a window, during idle playback and
  // during a generation: software WebGL on a small shared CPU is slow to render, so the check is
  // relative: a generation must not add main-thread work (inference on the main thread would fill it)
  const measure = (generate: boolean) =>
    page.evaluate(async (generate) => {
      const long: { start: number; ms: number }[] = [];
      const frames: number[] = [];
      const steps: number[] = []; // when the status showed a worker step
      const obs = new PerformanceObserver((l) => l.getEntries().forEach((e) => long.push({ start: e.startTime, ms: e.duration })));
      obs.observe({ type: "longtask" });
      const status = document.querySelector('[data-testid="status"]')!;
      const mo = new MutationObserver(() => /motion token \d+/.test(status.textContent ?? "") && steps.push(performance.now()));
      mo.observe(status, { childList: true, characterData: true, subtree: true });
      let on = true;
      const tick = (t: number): void => {
        frames.push(t);
        if (on) requestAnimationFrame(tick);
      };
      requestAnimationFrame(tick);
      const t0 = performance.now();
      if (generate) {
        window.__attt2m.last = null;
        (document.querySelector('[data-testid="generate"]') as HTMLButtonElement).click();
        while (window.__attt2m.last === null) await new Promise((r) => setTimeout(r, 20));
      } else await new Promise((r) => setTimeout(r, 1500));
      on = false;
      await new Promise((r) => setTimeout(r, 50));
      obs.disconnect();
      mo.disconnect();
      // the window ends at the last step: the result's own handling (building the heatmap,
      // starting playback) is not inference
      const t1 = generate ? steps[steps.length - 1] : t0 + 1500;
      const ms = t1 - t0;
      const busy = long.filter((e) => e.start >= t0 && e.start < t1).reduce((a, e) => a + e.ms, 0) / ms;
      return { ms, steps: steps.length, busy, fps: (1000 * frames.filter((t) => t >= t0 && t < t1).length) / ms };
    }, generate);
  const idle = await measure(false);
  const gen = await measure(true);
  const msg = `idle: ${JSON.stringify(idle)} generating: ${JSON.stringify(gen)}`;
  if (process.env.E2E_DEBUG) console.log(msg);
  expect(gen.steps, msg).toBeGreaterThan(10);
  // frames keep coming (a shared 2-core machine slows them, so the bound is loose) ...
  expect(gen.fps, msg).toBeGreaterThan(Math.min(10, idle.fps / 3));
  // ... because onnxruntime and the model live in the worker: the page itself never loaded them
  const pageResources = await page.evaluate(() => performance.getEntriesByType("resource").map((e) => e.name));
  expect(pageResources.filter((u) => /\.(wasm|onnx)$/.test(u))).toEqual([]);
  expect(w.errors).toEqual([]);
});

test("a still scene is not redrawn: before the first motion, and soon after a pause with the follow camera on", async ({ page }) => {
  // in a browser without a GPU every redraw is software WebGL on the cores the worker needs
  const w = watch(page);
  await openReady(page);
  const drawn = (ms: number): Promise<number> =>
    page.evaluate(async (ms) => {
      const a = window.__attt2m.renders();
      await new Promise((r) => setTimeout(r, ms));
      return window.__attt2m.renders() - a;
    }, ms);
  expect(await drawn(1000), "redraws of the empty scene in 1 s").toBe(0);
  await page.getByTestId("length").selectOption("4");
  await generate(page, "a person runs forward", 2);
  await expect(page.getByTestId("play")).toHaveAttribute("aria-label", "Pause");
  expect(await drawn(500), "redraws while playing").toBeGreaterThan(0);
  await expect(page.getByTestId("follow")).toBeChecked();
  await page.getByTestId("play").click();
  await page.waitForTimeout(2500); // the follow camera settles on the paused root (~1 s)
  expect(await drawn(1000), "redraws in 1 s, 2.5 s after pausing").toBe(0);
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
  await page.getByTestId("length").selectOption("2"); // 40 frames whatever seed "new sample" draws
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

test("guidance off: one batch row, Python's unguided tokens; the URL keeps the choice", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const g = await golden(page);
  const guided = g.cases[0].guidance;
  const off = g.cases.find((c) => c.guidance === 1);
  test.skip(guided === 1 || !off, "the shipped model samples without guidance: no switch to test");
  await expect(page.getByTestId("guidance")).toBeChecked();
  const on = await generate(page, off!.text, off!.seed);
  expect(on.guidance).toBe(guided);
  await page.getByTestId("guidance").uncheck();
  const r = await generate(page, off!.text, off!.seed);
  expect(r.guidance).toBe(1);
  expect(r.tokens, "unguided tokens = golden.json's unguided case").toEqual(off!.tokens);
  expect(r.tokens).not.toEqual(on.tokens);
  expect(page.url()).toContain("guide=0");
  await openReady(page, new URL(page.url()).pathname + new URL(page.url()).search); // a shared link
  await page.waitForFunction(() => window.__attt2m.last !== null);
  await expect(page.getByTestId("guidance")).not.toBeChecked();
  expect((await page.evaluate(() => window.__attt2m.last!)).tokens).toEqual(off!.tokens);
  expect(w.errors).toEqual([]);
});
