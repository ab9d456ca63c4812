import { defineConfig } from "@playwright/test";
import { fileURLToPath } from "node:url";

// Runs against the production build (vite build + vite preview), with Debian's Chromium.
// The build and its server are the tests' own, so that `npm test` runs while `npm run demo`
// serves web/dist on 4173: the build goes to test-results/e2e-dist (not web/dist, which the demo
// serves), the server listens on E2E_PORT (default 4174, not the demo's 4173), and neither takes
// Vite's per-project process lock (vite preview refuses a second preview of the same config
// while the demo's runs; the lock guards web/dist, which this build does not touch).
const port = Number(process.env.E2E_PORT ?? 4174);
const outDir = fileURLToPath(new URL("../test-results/e2e-dist", import.meta.url));
const vite = "node node_modules/vite/bin/vite.js";

export default defineConfig({
  testDir: ".",
  testMatch: "*.spec.ts",
  timeout: 180_000,
  expect: { timeout: 60_000 },
  workers: 1,
  fullyParallel: false,
  retries: 0,
  reporter: [["list"]],
  outputDir: "../test-results",
  use: {
    baseURL: `http://localhost:${port}`,
    viewport: { width: 1280, height: 800 },
    headless: true,
    acceptDownloads: true,
    launchOptions: {
      executablePath: process.env.CHROMIUM_PATH ?? "/usr/bin/chromium",
      args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
    },
  },
  webServer: {
    // Playwright empties outputDir (test-results/) before it starts this, so the build is fresh
    command: `${vite} build --config web/vite.config.ts --logLevel warn --bypass-lock --outDir "${outDir}" && ${vite} preview --config web/vite.config.ts --bypass-lock --outDir "${outDir}" --port ${port} --strictPort`,
    cwd: "..",
    url: `http://localhost:${port}`,
    reuseExistingServer: false, // always a fresh build; a busy port fails loudly (set E2E_PORT)
    timeout: 240_000,
    stdout: "ignore",
    stderr: "pipe",
  },
});
