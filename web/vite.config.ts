/// <reference types="vitest/config" />
import { defineConfig } from "vite";
import { fileURLToPath } from "node:url";

// COOP/COEP make the page crossOriginIsolated (ORT may use SharedArrayBuffer);
// the Content-Security-Policy itself is a <meta> tag in index.html so it also holds when
// web/dist is served by any static server.
const isolation = {
  "Cross-Origin-Opener-Policy": "same-origin",
  "Cross-Origin-Embedder-Policy": "require-corp",
};

export default defineConfig({
  root: fileURLToPath(new URL(".", import.meta.url)),
  // ATTT2M_PUBLIC_DIR serves another folder holding models/ (development against a scratch export)
  publicDir: process.env.ATTT2M_PUBLIC_DIR ?? fileURLToPath(new URL("../public", import.meta.url)),
  base: "./",
  build: {
    outDir: "dist",
    emptyOutDir: true,
    target: "es2022",
    chunkSizeWarningLimit: 2000,
  },
  worker: { format: "es" },
  server: { headers: isolation },
  preview: { headers: isolation },
  test: {
    root: fileURLToPath(new URL("..", import.meta.url)),
    include: ["web/test/**/*.test.ts"],
    environment: "node",
    testTimeout: 20000,
  },
});
