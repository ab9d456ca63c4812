import { test, expect } from "@playwright/test";
import { readFileSync, existsSync } from "node:fs";
import { execFileSync } from "node:child_process";
import { generate, openReady, watch } from "./helpers";

test("word swap: one click compares two prompts with the same seed, differing word highlighted", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("prompt").fill("a person waves with the left hand");
  await page.getByTestId("seed").fill("5");
  const chip = page.getByTestId("swap");
  await expect(chip).toHaveText("left → right");
  await page.evaluate(() => (window.__attt2m.last = null));
  await chip.click();
  await page.waitForFunction(() => window.__attt2m.last !== null && window.__attt2m.results.length === 2);
  const [a, b] = await page.evaluate(() => window.__attt2m.results);
  expect(a.text).toBe("a person waves with the left hand");
  expect(b.text).toBe("a person waves with the right hand");
  expect(a.seed).toBe(5);
  expect(b.seed).toBe(5);
  // soft: the rest of the view is still checked when an untrained model cannot tell the words apart
  expect.soft(JSON.stringify(a.joints) === JSON.stringify(b.joints), "the two prompts gave the same motion (an untrained model?)").toBe(false);
  const compare = page.getByTestId("compare");
  await expect(compare).toBeVisible();
  await expect(compare.locator("canvas")).toHaveCount(2);
  await expect(page.getByTestId("compare-caption-1").locator("mark")).toHaveText(["right"]);
  await expect(page.getByTestId("compare-caption-0").locator("mark")).toHaveText(["left"]);
  // synchronised playback: one clock drives both players
  await page.getByTestId("play").click();
  await page.getByTestId("scrub").fill("8");
  await expect(page.getByTestId("time")).toContainText("0.40");
  // the URL holds both prompts and the view
  const url = new URL(page.url());
  expect(url.searchParams.getAll("p")).toEqual([a.text, b.text]);
  expect(url.searchParams.get("view")).toBe("compare");
  expect(w.errors).toEqual([]);
});

test("compare view holds up to four prompts", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("prompt").fill("a person walks forward slowly");
  await page.getByTestId("tab-compare").click();
  await page.getByTestId("add-variant").click();
  await page.getByTestId("add-variant").click();
  await expect(page.getByTestId("add-variant")).toBeDisabled();
  await page.getByTestId("variant-3").fill("a person jumps");
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 150_000 });
  const rs = await page.evaluate(() => window.__attt2m.results.map((r) => r.text));
  expect(rs).toEqual(["a person walks forward slowly", "a person runs forward slowly", "a person walks backward slowly", "a person jumps"]);
  await expect(page.getByTestId("compare").locator("canvas")).toHaveCount(4);
  expect(w.errors).toEqual([]);
});

test("heatmap: one row per typed word; hover moves the time marker; playhead column highlighted", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const prompt = "A person walks forward, then turns LEFT counterclockwise.";
  const last = await generate(page, prompt, 9);
  const rows = page.getByTestId("heatmap").locator("[data-word]");
  const words = await rows.evaluateAll((els) => els.map((e) => (e as HTMLElement).dataset.word));
  expect(words).toEqual(["A", "person", "walks", "forward", ",", "then", "turns", "LEFT", "counterclockwise", "."]);
  await expect(rows.first().locator(".hm-cell")).toHaveCount(last.tokens.length);
  // the time axis: one tick slot per token, labelled in seconds at the token holding each whole second
  // (a token is frames_per_code / fps = 0.2 s), and the colour legend up to the strongest cell
  const ticks = page.getByTestId("heatmap-axis").locator(".hm-tick");
  await expect(ticks).toHaveCount(last.tokens.length);
  const labels = await ticks.evaluateAll((els) => els.map((e, k) => [k, e.textContent] as const).filter(([, t]) => t));
  const spt = await page.evaluate(() => {
    const m = window.__attt2m.manifest as { generator: { frames_per_code: number }; skeleton: { fps: number } };
    return m.generator.frames_per_code / m.skeleton.fps;
  });
  const secs = last.tokens.length * spt;
  const step = [1, 2, 5, 10, 20].find((s) => secs / s <= 8)!;
  expect(labels).toEqual(Array.from({ length: Math.ceil(secs / step - 1e-9) }, (_, n) => [Math.floor((n * step) / spt + 1e-9), `${n * step} s`]));
  const legend = page.getByTestId("heatmap-legend");
  await expect(legend).toBeVisible();
  const top = await rows.evaluateAll((els) => Math.max(...els.flatMap((r) => [...r.querySelectorAll<HTMLElement>(".hm-cell")].map((c) => Number(c.title.split(": ").pop())))));
  const shown = Number((await legend.locator("span").nth(2).textContent()) ?? "NaN");
  expect(Math.abs(shown - top)).toBeLessThan(0.006); // the cells' titles round to 3 decimals, the legend to 2
  // layers and heads: every option re-renders the same rows
  const layers = await page.getByTestId("hm-layer").locator("option").count();
  const heads = await page.getByTestId("hm-head").locator("option").count();
  expect(layers).toBeGreaterThan(1);
  expect(heads).toBeGreaterThan(1);
  await page.getByTestId("hm-layer").selectOption({ index: 1 });
  await page.getByTestId("hm-head").selectOption({ index: heads - 1 });
  await expect(rows).toHaveCount(words.length);
  await page.getByTestId("play").click(); // pause
  const k = Math.min(3, last.tokens.length - 1);
  await rows.nth(2).locator(".hm-cell").nth(k).hover();
  await expect(page.getByTestId("scrub")).toHaveValue(String(4 * k));
  await expect(rows.nth(0).locator(".hm-cell").nth(k)).toHaveClass(/now/);
  await expect(rows.last().locator(".hm-cell").nth(k)).toHaveClass(/col/); // the hovered column is marked
  await page.mouse.move(2, 2); // leaving the heatmap ends the preview
  await expect(rows.last().locator(".hm-cell.col")).toHaveCount(0);
  expect(w.errors).toEqual([]);
});

test("share link reproduces the motion; BVH and JSON downloads", async ({ page, context }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("length").selectOption("4");
  const last = await generate(page, "a man kicks with the right leg", 77);
  expect(last.tokens.length).toBe(20); // 4 s at 20 fps = 80 frames = 20 codes
  const url = page.url();
  expect(new URL(url).searchParams.get("seed")).toBe("77");

  const other = await context.newPage();
  const w2 = watch(other);
  await other.goto(url);
  await other.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 120_000 });
  const again = await other.evaluate(() => window.__attt2m.last!);
  expect(again.text).toBe(last.text);
  expect(again.tokens).toEqual(last.tokens);
  expect(await other.getByTestId("prompt").inputValue()).toBe(last.text);
  expect(await other.getByTestId("length").inputValue()).toBe("4");

  const [dj] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-json").click()]);
  expect(dj.suggestedFilename()).toBe("a-man-kicks-with-the-right-leg-seed77.json");
  const json = JSON.parse(readFileSync((await dj.path())!, "utf8"));
  for (const k of ["text", "seed", "fps", "tokens", "joints", "frames", "skeleton"]) expect(json).toHaveProperty(k);
  expect(json.text).toBe(last.text);
  expect(json.seed).toBe(77);
  expect(json.tokens).toEqual(last.tokens);
  expect(json.joints.length).toBe(80);
  expect(json.fps).toBe(20);

  const [db] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-bvh").click()]);
  const bvh = readFileSync((await db.path())!, "utf8");
  expect(bvh.startsWith("HIERARCHY\nROOT pelvis")).toBe(true);
  expect(bvh).toContain("Frames: 80");
  expect(bvh).toContain("Frame Time: 0.050000");
  if (existsSync("/usr/bin/blender")) {
    // Blender imports it: 22 bones, 80 frames at 20 fps, the root where the motion has it.
    // (Debian's Blender 3.4 importer opens files with mode 'rU', gone in Python 3.11: patched here.)
    const script = [
      "import bpy, builtins, json, sys",
      "import io_anim_bvh.import_bvh as ib",
      "ib.open = lambda p, m='r', *a, **k: builtins.open(p, m.replace('U', ''), *a, **k)",
      "bpy.ops.wm.read_factory_settings(use_empty=True)",
      "bpy.ops.import_anim.bvh(filepath=sys.argv[-1], update_scene_fps=True)",
      "arm = [o for o in bpy.data.objects if o.type == 'ARMATURE'][0]",
      "sc = bpy.context.scene; r = arm.animation_data.action.frame_range; sc.frame_set(int(r[0]) + 10)",
      "print('RESULT' + json.dumps({'bones': len(arm.data.bones), 'frames': int(r[1] - r[0] + 1), 'fps': sc.render.fps / sc.render.fps_base, 'root': list(arm.matrix_world @ arm.pose.bones['pelvis'].head)}))",
    ].join("\n");
    const out = execFileSync("/usr/bin/blender", ["-b", "--factory-startup", "--python-expr", script, "--", (await db.path())!], { encoding: "utf8", timeout: 120_000 });
    const line = out.split("\n").find((l) => l.startsWith("RESULT"));
    expect(line, out.slice(-2000)).toBeTruthy();
    const res = JSON.parse(line!.slice(6));
    expect(res.bones).toBe(22);
    expect(res.frames).toBe(80);
    expect(res.fps).toBeCloseTo(20, 5);
    const [x, y, z] = last.joints[10][0]; // Blender is z up: (x, y, z) -> (x, -z, y)
    res.root.forEach((v: number, i: number) => expect(v).toBeCloseTo([x, -z, y][i], 3));
  }
  expect(w.errors).toEqual([]);
  expect(w2.errors).toEqual([]);
});

test("on a phone: controls of at least 24 px, and the player scrolls into view after Generate", async ({ browser }) => {
  const context = await browser.newContext({ viewport: { width: 390, height: 844 }, isMobile: true, hasTouch: true });
  const page = await context.newPage();
  const w = watch(page);
  await openReady(page);
  await generate(page, "a person jumps up and down", 2);
  const small = await page.evaluate(() =>
    [...document.querySelectorAll<HTMLElement>("button, input, select, textarea, summary, a")]
      .filter((e) => e.offsetParent !== null)
      .map((e) => ({ what: e.id || e.dataset.testid || (e.textContent ?? "").slice(0, 30), box: e.getBoundingClientRect() }))
      .filter(({ box }) => box.width < 24 || box.height < 24)
      .map(({ what, box }) => `${what}: ${Math.round(box.width)} x ${Math.round(box.height)}`),
  );
  expect(small).toEqual([]);
  await expect.poll(async () => {
    const b = (await page.getByTestId("player").boundingBox())!;
    return b.y >= 0 && b.y + b.height <= 844 + 1;
  }, { message: "the player is in view after Generate" }).toBe(true);
  expect(await page.evaluate(() => scrollY)).toBeGreaterThan(0);
  expect(w.errors).toEqual([]);
  await context.close();
});

test("the page has a favicon", async ({ page }) => {
  await page.goto("/");
  const href = await page.locator('link[rel="icon"]').getAttribute("href");
  expect(href).toBeTruthy();
  const res = await page.request.get(new URL(href!, page.url()).href);
  expect(res.ok()).toBe(true);
  expect(res.headers()["content-type"]).toContain("image/svg+xml");
  expect((await res.text()).startsWith("<svg")).toBe(true);
});

test("words the model was not trained on are named under the prompt, in the status and in the heatmap", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const note = page.getByTestId("vocab-note");
  await page.getByTestId("prompt").fill("a person walks forward");
  await expect(note).toBeHidden();
  await page.getByTestId("prompt").fill("a person picks up a box");
  await expect(note).toHaveText("The model has not seen 'picks' or 'box'; it will guess.");
  await generate(page, "a person picks up a box", 1);
  await expect(page.getByTestId("status")).toContainText("the model has not seen 'picks' or 'box'; it will guess");
  const unseen = await page.getByTestId("heatmap").locator(".hm-word.hm-unseen").allTextContents();
  expect(unseen).toEqual(["picks", "box"]);
  await page.getByTestId("prompt").fill("一个人在跳舞 🕺");
  await expect(note).toHaveText("No word of this prompt is one the model was trained on (English motion captions): it will guess.");
  expect(w.errors).toEqual([]);
});

test("samples view: four seeds of one prompt side by side; one becomes the main motion, its seed in the URL", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  await page.getByTestId("prompt").fill("a person waves with the right hand");
  await page.getByTestId("seed").fill("20");
  await page.getByTestId("tab-samples").click();
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null && window.__attt2m.results.length === 4);
  const results = await page.evaluate(() => window.__attt2m.results);
  expect(results.map((r) => r.seed)).toEqual([20, 21, 22, 23]);
  expect(new Set(results.map((r) => r.text))).toEqual(new Set(["a person waves with the right hand"]));
  const compare = page.getByTestId("compare");
  await expect(compare.locator("canvas")).toHaveCount(4);
  await expect(page.getByTestId("sample-caption-2")).toContainText("seed 22");
  expect(new URL(page.url()).searchParams.get("view")).toBe("samples");
  // each sample is the motion that seed gives alone (the batch is bit for bit the single runs)
  await page.getByTestId("sample-pick-2").click();
  await expect(page.getByTestId("seed")).toHaveValue("22");
  await expect(page.getByTestId("player")).toBeVisible();
  const url = new URL(page.url());
  expect([url.searchParams.get("seed"), url.searchParams.get("view")]).toEqual(["22", "single"]);
  const picked = await page.evaluate(() => window.__attt2m.last);
  expect(picked!.tokens).toEqual(results[2].tokens);
  const alone = await generate(page, "a person waves with the right hand", 22);
  expect(alone.tokens).toEqual(results[2].tokens);
  expect(w.errors).toEqual([]);
});

test("body / skeleton / both: the body by default, the switch changes the view, the URL keeps it through a reload, every cell follows it", async ({ page }) => {
  const w = watch(page);
  await openReady(page);
  const show = page.getByTestId("show");
  const canvas = page.getByTestId("player");
  const legend = page.locator("#view-single").getByTestId("body-legend");
  await expect(show).toHaveValue("body");
  await page.getByTestId("length").selectOption("2");
  await generate(page, "a person waves with the left hand", 5);
  expect(new URL(page.url()).searchParams.has("show")).toBe(false); // body: the default, not in the link
  await expect(canvas).toHaveAttribute("data-show", "body");
  // with the manifest's rig the segments follow the joints' rotations; without one, one shape per bone
  const rig = await page.evaluate(() => !!(window.__attt2m.manifest as { skeleton: { rig?: unknown } }).skeleton.rig);
  await expect(canvas).toHaveAttribute("data-body", rig ? "rigid" : "bones");
  await expect(legend).toBeVisible();
  await expect(legend).toContainText("left");
  await expect(legend).toContainText("right");
  // a still scene (paused, frame 0, the camera framing the whole motion) to compare pixels
  await page.getByTestId("play").click();
  await expect(page.getByTestId("play")).toHaveAttribute("aria-label", "Play");
  await page.getByTestId("scrub").fill("0");
  await page.getByTestId("follow").uncheck();
  const still = async () => {
    await page.waitForFunction(async () => {
      const r = window.__attt2m.renders();
      await new Promise((ok) => setTimeout(ok, 400));
      return window.__attt2m.renders() === r;
    }, null, { timeout: 30_000 });
    return canvas.screenshot();
  };
  const body = await still();
  await show.selectOption("skeleton");
  await expect(canvas).toHaveAttribute("data-show", "skeleton");
  await expect(legend).toBeHidden();
  expect(new URL(page.url()).searchParams.get("show")).toBe("skeleton");
  const skeleton = await still();
  expect(Buffer.compare(body, skeleton), "the skeleton looks like the body").not.toBe(0);
  await show.selectOption("both");
  await expect(legend).toBeVisible();
  const both = await still();
  expect(Buffer.compare(both, skeleton)).not.toBe(0);
  expect(Buffer.compare(both, body)).not.toBe(0);
  await show.selectOption("body");
  expect(Buffer.compare(await still(), body), "the same frame drawn twice differs: the comparisons above prove nothing").toBe(0);
  expect(new URL(page.url()).searchParams.has("show")).toBe(false);

  // the switch survives a reload (the link regenerates the motion, drawn as a skeleton)
  await page.locator("body").click({ position: { x: 5, y: 5 } });
  await page.keyboard.press("b"); // body -> skeleton
  await expect(show).toHaveValue("skeleton");
  expect(new URL(page.url()).searchParams.get("show")).toBe("skeleton");
  expect(new URL(page.url()).searchParams.get("seed")).toBe("5"); // the rest of the link kept
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.reload();
  await page.waitForFunction(() => window.__attt2m.last !== null, null, { timeout: 120_000 });
  await expect(show).toHaveValue("skeleton");
  await expect(canvas).toHaveAttribute("data-show", "skeleton");
  await expect(legend).toBeHidden();

  // every cell of the samples view draws what the switch says; a new generation keeps show= in the link
  await show.selectOption("both");
  await page.getByTestId("tab-samples").click();
  await page.evaluate(() => (window.__attt2m.last = null));
  await page.getByTestId("generate").click();
  await page.waitForFunction(() => window.__attt2m.last !== null && window.__attt2m.results.length === 4);
  const cells = page.getByTestId("compare");
  await expect(cells.locator('canvas[data-show="both"]')).toHaveCount(4);
  await expect(cells.getByTestId("body-legend").filter({ visible: true })).toHaveCount(4);
  expect(new URL(page.url()).searchParams.get("show")).toBe("both");
  await show.selectOption("skeleton");
  await expect(cells.locator('canvas[data-show="skeleton"]')).toHaveCount(4);
  await expect(cells.getByTestId("body-legend").filter({ visible: true })).toHaveCount(0);
  expect(w.errors).toEqual([]);
});

test("variety: the slider sets the sampling temperature (Python's tokens at it), the URL and the JSON keep it, a reload restores it; a bad value is named", async ({ page }) => {
  const w = watch(page);
  const fx = JSON.parse(readFileSync(new URL("../web/test/fixtures/variety.json", import.meta.url), "utf8"));
  await openReady(page);
  const slider = page.getByTestId("variety");
  const dflt = await page.evaluate(() => (window.__attt2m.manifest as { sampling: { temperature: number } }).sampling.temperature);
  await expect(slider).toHaveValue(String(dflt));
  await expect(page.getByTestId("variety-value")).toContainText("(default)");
  const c = fx.model.cases.find((k: { temperature: number }) => k.temperature === 0.85);
  await slider.focus();
  for (let k = 0; k < Math.round((0.85 - dflt) / 0.05); k++) await page.keyboard.press("ArrowRight"); // the slider's, not the player's shortcut
  await expect(slider).toHaveValue("0.85");
  await expect(page.getByTestId("variety-value")).toHaveText("0.85");
  const r = await generate(page, c.text, c.seed);
  expect(r.temperature).toBe(0.85);
  expect(r.tokens, "Python's tokens at temperature 0.85 (web/test/fixtures/variety.json)").toEqual(c.tokens);
  expect(new URL(page.url()).searchParams.get("variety")).toBe("0.85");
  const [dj] = await Promise.all([page.waitForEvent("download"), page.getByTestId("download-json").click()]);
  expect(JSON.parse(readFileSync((await dj.path())!, "utf8")).sampling.temperature).toBe(0.85);

  await page.evaluate(() => (window.__attt2m.last = null));
  await openReady(page, new URL(page.url()).pathname + new URL(page.url()).search); // the shared link
  await page.waitForFunction(() => window.__attt2m.last !== null);
  await expect(slider).toHaveValue("0.85");
  expect((await page.evaluate(() => window.__attt2m.last!)).tokens).toEqual(c.tokens);

  // a bad value: named in the status, the default used, the rest of the link loads
  await openReady(page, `/?p=${encodeURIComponent(c.text)}&seed=${c.seed}&variety=abc&show=skeleton`);
  await page.waitForFunction(() => window.__attt2m.last !== null);
  await expect(page.getByTestId("status")).toContainText("variety “abc” is not a number from 0.3 to 1.3");
  await expect(slider).toHaveValue(String(dflt));
  await expect(page.getByTestId("show")).toHaveValue("skeleton");
  const back = await page.evaluate(() => window.__attt2m.last!);
  expect([back.text, back.seed, back.temperature]).toEqual([c.text, c.seed, dflt]);
  expect(new URL(page.url()).searchParams.has("variety"), "the default is left out of the link").toBe(false);
  expect(w.errors).toEqual([]);
});
