// The benchmarks time a generation "with the page otherwise idle": after pausing the previous
// motion they wait until the three.js players have drawn nothing for `quietMs` (the follow camera
// still easing, for instance). Headless Chromium renders WebGL with SwiftShader on the same 2
// cores as the inference worker, so one redraw costs tens of ms of CPU there (docs/bench.md).
// -> ms waited; the page's player redraws at most until `maxMs` (then the bench goes on anyway
// and says so: `still: false`).
export async function untilStill(page, quietMs = 200, maxMs = 3000) {
  return page.evaluate(
    async ([quiet, max]) => {
      const t0 = performance.now();
      let n = window.__attt2m.renders();
      let since = t0;
      while (performance.now() - t0 < max) {
        await new Promise((r) => setTimeout(r, 25));
        const m = window.__attt2m.renders();
        if (m !== n) [n, since] = [m, performance.now()];
        else if (performance.now() - since >= quiet) return { waitedMs: performance.now() - t0, still: true };
      }
      return { waitedMs: performance.now() - t0, still: false };
    },
    [quietMs, maxMs],
  );
}
