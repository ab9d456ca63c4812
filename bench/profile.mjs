// A new, empty Chromium profile on disk for one benchmark context (docs/journal.md "Opening the app
// again"): unlike an incognito context (Playwright's newContext) it keeps V8's code cache, so a
// return visit finds ORT's compiled WebAssembly as a person's browser does. The app is opened
// `settleMs` after the browser starts: a newly started Chromium keeps a core busy with its own
// start for a while (its omnibox popup's WebUI renderer, ~1 s of CPU in a trace).
import { chromium } from "@playwright/test";
import { mkdtempSync, rmSync } from "node:fs";
import os from "node:os";
import path from "node:path";

export const settle = (ms) => new Promise((r) => setTimeout(r, ms));

const dirs = new Set();
process.on("exit", () => dirs.forEach((dir) => rmSync(dir, { recursive: true, force: true }))); // also after an error exit

/** -> {context, close()}; close() shuts the browser and removes the profile folder. */
export async function newProfile(launchOptions, settleMs) {
  const dir = mkdtempSync(path.join(os.tmpdir(), "attt2m-bench-profile-"));
  dirs.add(dir);
  const context = await chromium.launchPersistentContext(dir, launchOptions);
  await settle(settleMs);
  return {
    context,
    async close() {
      await context.close();
      rmSync(dir, { recursive: true, force: true });
      dirs.delete(dir);
    },
  };
}
