/// <reference types="vitest/config" />
import { defineConfig, type Plugin } from "vite";
import { fileURLToPath } from "node:url";

// COOP/COEP make the page crossOriginIsolated (ORT may use SharedArrayBuffer);
// the Content-Security-Policy itself is a <meta> tag in index.html so it also holds when
// web/dist is served by any static server.
const isolation = {
  "Cross-Origin-Opener-Policy": "same-origin",
  "Cross-Origin-Embedder-Policy": "require-corp",
};

// `vite preview` (the local demo server) gzips responses on the fly, the .onnx graphs (their type
// is unknown to it) and ORT's .wasm included: on this 2-core machine that cost ~3.3 s of CPU
// for the graphs (7 % fewer bytes, 38.0 -> 34.6 MB) and ~0.45 s for the 14.8 MB .wasm of ORT 1.31 on a first visit
// (docs/bench.md). On localhost the bytes cost nothing, so these go out as they are; a static host
// on a real network should serve a precompressed .wasm instead.
const uncompressedWeights: Plugin = {
  name: "attt2m:uncompressed-weights",
  configurePreviewServer(server) {
    server.middlewares.use((req, _res, next) => {
      if (req.url && /\.(onnx|weights|wasm)(\?|$)/.test(req.url)) delete req.headers["accept-encoding"];
      next();
    });
  },
};

export default defineConfig({
  plugins: [uncompressedWeights],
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
