import { expect, type Page } from "@playwright/test";

export interface Last {
  text: string;
  seed: number;
  guidance: number;
  temperature: number;
  tokens: number[];
  joints: number[][][];
}

/** Page errors (uncaught exceptions) and dialogs (alert from injected script) fail the test. */
export function watch(page: Page): { errors: string[] } {
  const errors: string[] = [];
  page.on("pageerror", (e) => errors.push(e.message));
  page.on("dialog", (d) => {
    errors.push(`dialog opened: ${d.message()}`);
    void d.dismiss();
  });
  return { errors };
}

export async function openReady(page: Page, path = "/"): Promise<void> {
  await page.goto(path);
  await page.waitForFunction(() => window.__attt2m?.ready === true || window.__attt2m?.error !== null, null, { timeout: 120_000 });
  const err = await page.evaluate(() => window.__attt2m.error);
  expect(err, "the model failed to load").toBeNull();
}

/** Clicks Generate and waits for a new result; returns it. */
export async function generate(page: Page, prompt: string, seed?: number): Promise<Last> {
  await page.getByTestId("prompt").fill(prompt);
  if (seed !== undefined) await page.getByTestId("seed").fill(String(seed));
  const before = await page.evaluate(() => window.__attt2m.last);
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null || document.querySelector('[data-testid="status"]')?.getAttribute("data-kind") === "error", null, { timeout: 120_000 });
  const last = await page.evaluate(() => window.__attt2m.last);
  if (!last) {
    const status = await page.getByTestId("status").textContent();
    throw new Error(`generation failed: ${status} (previous: ${before?.text})`);
  }
  return last;
}

export async function golden(page: Page): Promise<{ cases: { text: string; seed: number; guidance: number; tokens: number[]; frames: number; joints_sample: { frames: number[]; values: number[][][] } }[] }> {
  const res = await page.request.get("/models/golden.json");
  expect(res.ok(), "public/models/golden.json is missing: run the export").toBe(true);
  return res.json();
}

declare global {
  interface Window {
    __attt2m: { ready: boolean; error: string | null; last: Last | null; results: Last[]; fromCache: boolean | null; manifest: unknown; renders: () => number };
  }
}
