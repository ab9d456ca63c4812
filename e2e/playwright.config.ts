import { defineConfig } from "@playwright/test";

// Runs against the production build (vite build + vite preview), with Debian's Chromium.
const port = Number(process.env.E2E_PORT ?? 4173);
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
    command: `${vite} build --config web/vite.config.ts --logLevel warn && ${vite} preview --config web/vite.config.ts --port ${port} --strictPort`,
    cwd: "..",
    url: `http://localhost:${port}`,
    reuseExistingServer: false, // always a fresh build; a busy port fails loudly (set E2E_PORT)
    timeout: 240_000,
    stdout: "ignore",
    stderr: "pipe",
  },
});
