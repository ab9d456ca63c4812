// Screenshots of each view for docs/web.md: SCREENSHOTS=1 npx playwright test --config e2e/playwright.config.ts screenshots
import { test } from "@playwright/test";
import { generate, openReady } from "./helpers";

const out = (name: string): string => new URL(`../docs/img/${name}.png`, import.meta.url).pathname;
test.skip(!process.env.SCREENSHOTS, "set SCREENSHOTS=1 to (re)write docs/img/*.png");

test("generate view with heatmap (1280x800)", async ({ page }) => {
  await openReady(page);
  await generate(page, "a person walks forward and waves with the left hand", 7);
  await page.waitForTimeout(1500);
  await page.screenshot({ path: out("generate"), fullPage: true });
  await page.getByTestId("heatmap").screenshot({ path: out("heatmap") });
});

test("heatmap of a combination held out of training (test_unseen)", async ({ page }) => {
  await openReady(page);
  await generate(page, "a person jogs backwards", 3);
  await page.waitForTimeout(1500);
  await page.getByTestId("heatmap").screenshot({ path: out("heatmap_unseen") });
});

test("word-swap compare view", async ({ page }) => {
  await openReady(page);
  await page.getByTestId("prompt").fill("a person walks forward and waves with the left hand");
  await page.getByTestId("seed").fill("7");
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("swap").first().click();
  await page.waitForFunction(() => window.__attt2m.results.length === 2 && window.__attt2m.last !== null);
  await page.waitForTimeout(1500);
  await page.screenshot({ path: out("compare"), fullPage: true });
});

test("narrow window", async ({ page }) => {
  await page.setViewportSize({ width: 420, height: 860 });
  await openReady(page);
  await generate(page, "a person jumps up and down", 2);
  await page.waitForTimeout(1000);
  await page.screenshot({ path: out("narrow"), fullPage: true });
});

test("loading state", async ({ page }) => {
  let release: () => void = () => {};
  const held = new Promise<void>((r) => (release = r));
  await page.route("**/models/text_encoder.onnx", async (route) => {
    await held; // hold the biggest file back so the progress bar is caught part-way
    await route.continue();
  });
  await page.goto("/");
  await page.waitForFunction(() => document.querySelector("#loadbar-text")?.textContent?.includes("MB"));
  await page.screenshot({ path: out("loading") });
  release();
});

test("error state", async ({ page }) => {
  await page.route("**/models/generator_step.onnx", (r) => r.fulfill({ status: 404, body: "not found" }));
  await page.goto("/");
  await page.waitForFunction(() => window.__attt2m.error !== null);
  await page.screenshot({ path: out("error") });
});

test("timeline view: three segments, the second under the playhead", async ({ page }) => {
  await openReady(page, "/?view=timeline&seed=3&seg=auto:a%20person%20walks%20forward&seg=2.0:jumps%20in%20place&seg=auto:waves%20the%20right%20hand");
  await page.waitForFunction(() => window.__attt2m.last !== null);
  await page.getByTestId("play").click(); // pause
  await page.getByTestId("segment-mark").nth(1).click();
  await page.waitForTimeout(1500);
  await page.screenshot({ path: out("timeline"), fullPage: true });
});
