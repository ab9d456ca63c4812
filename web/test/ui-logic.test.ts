import { describe, expect, it } from "vitest";
import { readFileSync, existsSync } from "node:fs";
import { pathToFileURL } from "node:url";
import { applySwap, diffWords, findSwaps } from "../src/swaps";
import { parseVariety, readShare, withShow, writeShare } from "../src/share";
import { parseManifest, ManifestError } from "../src/manifest";
import { Timeline } from "../src/timeline";

describe("swap suggestions", () => {
  it("finds every swappable word, keeps case, and swaps both ways", () => {
    const p = "A person Walks forward, turns LEFT and runs clockwise slowly";
    expect(findSwaps(p).map((s) => `${s.from}->${s.to}`)).toEqual(["Walks->Runs", "forward->backward", "LEFT->RIGHT", "runs->walks", "clockwise->counterclockwise", "slowly->quickly"]);
    expect(applySwap(p, findSwaps(p)[2])).toBe("A person Walks forward, turns RIGHT and runs clockwise slowly");
    expect(findSwaps("counterclockwise")[0].to).toBe("clockwise");
    expect(findSwaps("leftover walkway")).toEqual([]); // whole words only
  });
  it("marks only the words that differ", () => {
    const d = diffWords("a person waves with the left hand", "a person waves with the right hand");
    expect(d.filter((x) => x.changed).map((x) => x.text)).toEqual(["right"]);
    expect(d.map((x) => x.text).join("")).toBe("a person waves with the right hand");
    expect(diffWords("walk forward", "walk forward").some((x) => x.changed)).toBe(false);
    expect(diffWords("a person walks", "a person quickly walks").filter((x) => x.changed).map((x) => x.text)).toEqual(["quickly"]);
  });
});

describe("share URL", () => {
  it("round-trips prompts, seed, length and view", () => {
    const s = { prompts: ["a person waves with the left hand", "a person waves with the right hand & 😀"], seed: -42, length: "4", view: "compare" as const };
    expect(readShare(writeShare(s))).toEqual(s);
    expect(readShare(writeShare({ ...s, view: "single" })).prompts).toEqual([s.prompts[0]]);
  });
  it("keeps guidance off (guide=0) and leaves it out when on", () => {
    const s = { prompts: ["a person jumps"], seed: 1, length: "auto", view: "single" as const };
    expect(writeShare({ ...s, guided: false })).toContain("guide=0");
    expect(readShare(writeShare({ ...s, guided: false }))).toEqual({ ...s, length: undefined, guided: false });
    expect(writeShare({ ...s, guided: true })).not.toContain("guide");
    expect(readShare("?guide=yes")).toEqual({});
  });
  it("keeps the player's show=skeleton / both, leaves it out for the body (the default), ignores unknown values", () => {
    const s = { prompts: ["a person jumps"], seed: 1, length: "4", view: "single" as const };
    expect(readShare(writeShare({ ...s, show: "skeleton" })).show).toBe("skeleton");
    expect(readShare(writeShare({ ...s, show: "both" })).show).toBe("both");
    expect(writeShare({ ...s, show: "body" })).not.toContain("show");
    expect(readShare(writeShare(s)).show).toBeUndefined();
    expect(readShare("?show=mesh").show).toBeUndefined();
    expect(readShare("?show=Skeleton").show).toBeUndefined();
    // the switch rewrites only show, keeping the rest of the link
    expect(withShow("?p=a+b&seed=3&view=single", "both")).toBe("?p=a+b&seed=3&view=single&show=both");
    expect(withShow("?p=a&show=both", "skeleton")).toBe("?p=a&show=skeleton");
    expect(withShow("?p=a&show=both", "body")).toBe("?p=a");
    expect(withShow("?show=skeleton", "body")).toBe("");
  });
  it("keeps the variety (variety=0.85), leaves out the default, and names a bad value while the rest loads", () => {
    const s = { prompts: ["a person jumps"], seed: 3, length: "auto", view: "single" as const };
    const dflt = { variety: 0.7 };
    expect(writeShare({ ...s, variety: 0.85 }, dflt)).toBe("?p=a+person+jumps&seed=3&view=single&variety=0.85");
    expect(readShare(writeShare({ ...s, variety: 0.85 }, dflt))).toEqual({ ...s, length: undefined, variety: 0.85 });
    expect(writeShare({ ...s, variety: 0.7 }, dflt)).not.toContain("variety");
    expect(writeShare(s, dflt)).not.toContain("variety");
    for (const v of [0.3, 0.35, 1, 1.3, 0.83]) expect(readShare(writeShare({ ...s, variety: v }, dflt)).variety, String(v)).toBe(v);
    expect(readShare("?variety=1").variety).toBe(1);
    expect(readShare("?variety=.5").variety).toBe(0.5);
    expect(parseVariety("0.85")).toBe(0.85);
    for (const bad of ["abc", "", "0.2", "1.35", "-0.5", "1e0", "NaN", "Infinity", "0x1", " 0.8", "0.8.1", "0,8"]) {
      expect(parseVariety(bad), bad).toBeNull();
      const r = readShare(`?p=a+walk&seed=5&variety=${encodeURIComponent(bad)}&show=both`);
      expect(r.variety, bad).toBeUndefined();
      expect(r.problems, bad).toHaveLength(1);
      expect(r.problems![0], bad).toContain("variety");
      expect(r.problems![0], bad).toContain(`“${bad}”`);
      expect(r.problems![0]).toContain("from 0.3 to 1.3");
      // the rest of the link still loads
      expect({ prompts: r.prompts, seed: r.seed, show: r.show }).toEqual({ prompts: ["a walk"], seed: 5, show: "both" });
    }
    expect(readShare("?variety=" + "9".repeat(40)).problems![0]).toContain("“" + "9".repeat(20) + "”"); // the message quotes at most 20 characters
    expect(readShare("?p=a&seed=1").problems).toBeUndefined();
  });
  it("ignores malformed values", () => {
    expect(readShare("?seed=1e9&len=abc&view=evil")).toEqual({});
    expect(readShare("?p=a&p=b&p=c&p=d&p=e").prompts).toHaveLength(4);
  });
});

describe("manifest validation", () => {
  const path = process.env.ATTT2M_PUBLIC_DIR ? pathToFileURL(`${process.env.ATTT2M_PUBLIC_DIR}/models/manifest.json`) : new URL("../../public/models/manifest.json", import.meta.url);
  it.skipIf(!existsSync(path))("accepts the shipped manifest and names the first bad field", () => {
    const good = JSON.parse(readFileSync(path, "utf8"));
    expect(parseManifest(structuredClone(good)).skeleton.n_joints).toBe(good.skeleton.n_joints);
    const bad = (edit: (m: any) => void) => {
      const m = structuredClone(good);
      edit(m);
      return () => parseManifest(m);
    };
    expect(bad((m) => (m.format = "x"))).toThrow(/"format"/);
    expect(bad((m) => delete m.generator.end_id)).toThrow(ManifestError);
    expect(bad((m) => delete m.generator.end_id)).toThrow(/missing field "generator.end_id"/);
    expect(bad((m) => (m.generator.end_id = 3))).toThrow(/end_id/);
    expect(bad((m) => m.normalisation.mean.pop())).toThrow(/"normalisation.mean" has/);
    expect(bad((m) => (m.files.vq_decoder.sha256 = "abc"))).toThrow(/files.vq_decoder.sha256/);
    expect(bad((m) => (m.skeleton.parents[3] = 7))).toThrow(/parents\[3\]/);
    expect(bad((m) => (m.sampling.rng = "xorshift"))).toThrow(/sampling.rng/);
    expect(bad((m) => delete m.sampling.guidance)).toThrow(/"sampling.guidance"/);
    expect(bad((m) => (m.sampling.guidance = -1))).toThrow(/"sampling.guidance" must be >= 0/);
    expect(bad((m) => delete m.skeleton.grounding)).toThrow(/missing field "skeleton.grounding.contact_dims"/);
    expect(bad((m) => (m.skeleton.grounding.foot_joints[2] = 22))).toThrow(/grounding.foot_joints/);
    expect(bad((m) => m.skeleton.grounding.foot_joints.pop())).toThrow(/grounding.foot_joints" has 3 entries/);
    expect(bad((m) => (m.skeleton.grounding.floor_quantile = 2))).toThrow(/floor_quantile/);
    expect(bad((m) => delete m.skeleton.rig)).toThrow(/missing field "skeleton.rig"/);
    expect(bad((m) => m.skeleton.rig.rest_offsets.pop())).toThrow(/"skeleton.rig.rest_offsets" must list 22 offsets/);
    expect(bad((m) => (m.skeleton.rig.legs[0][3] = 5))).toThrow(/each ankle and toe must be in grounding.foot_joints/);
    expect(bad((m) => (m.skeleton.rig.frames[0][2] = 30))).toThrow(/"skeleton.rig.frames.0" must list 5 joints below 22/);
    expect(bad((m) => m.skeleton.rig.smoothing.push(0))).toThrow(/odd number/);
    expect(parseManifest({ ...structuredClone(good), skeleton: { ...structuredClone(good.skeleton), rig: null } }).skeleton.rig).toBeNull();
    expect(bad((m) => delete m.decoder)).toThrow(/"decoder.reads_sentence"/);
    expect(bad((m) => (m.decoder.reads_sentence = !m.decoder.reads_sentence))).toThrow(/"decoder.inputs" must be/);
  });
});

describe("Timeline", () => {
  it("advances with speed, loops or stops at the end", () => {
    const t = new Timeline(20);
    t.reset(10);
    t.toggle();
    t.tick(1000);
    t.tick(1100); // 0.1 s at 20 fps = 2 frames
    t.tick(1200);
    expect(t.shown).toBe(4);
    t.tick(2200); // a long gap (tab in the background) counts as at most 0.1 s
    expect(t.shown).toBe(6);
    t.setSpeed(2);
    t.tick(2250); // 0.05 s x 2 = 2 frames
    expect(t.shown).toBe(8);
    t.tick(2300); // 2 more: wraps to the start
    expect(t.shown).toBe(0);
    t.loop = false;
    for (const now of [2400, 2500, 2600]) t.tick(now); // 12 frames: past the end -> stops on the last
    expect(t.shown).toBe(9);
    expect(t.playing).toBe(false);
    t.preview = 3;
    expect(t.shown).toBe(3);
  });
});

describe("a timeline of prompts: the link and the clock", () => {
  it("the link holds every segment as typed, in order, and says what it could not read", () => {
    const segments = [{ text: "a person walks forward", length: "" }, { text: "jumps: in place & 😀", length: "2.0" }, { text: "waves", length: "12" }];
    const s = { prompts: ["a person walks forward"], seed: 3, length: "auto", view: "timeline" as const, segments };
    const url = writeShare(s);
    expect(new URLSearchParams(url).getAll("seg")).toEqual(["auto:a person walks forward", "2.0:jumps: in place & 😀", "12:waves"]);
    expect(new URLSearchParams(url).getAll("p")).toEqual([]);
    expect(readShare(url)).toEqual({ seed: 3, view: "timeline", segments });
    // a segment without a length: the model decides, and the link says so; the rest is kept
    const r = readShare("?view=timeline&seg=auto:walk&seg=jump&seg=abc:wave");
    expect(r.segments).toEqual([{ text: "walk", length: "" }, { text: "jump", length: "" }, { text: "wave", length: "abc" }]);
    expect(r.problems).toEqual(["the link's segment 2 “jump” has no length (seg=SECONDS:PROMPT or seg=auto:PROMPT): the model decides its length"]);
    const many = readShare(`?view=timeline&${Array.from({ length: 20 }, (_, k) => `seg=auto:s${k}`).join("&")}`);
    expect(many.segments).toHaveLength(16);
    expect(many.problems![0]).toContain("20 segments: the first 16 are shown");
  });

  it("the clock waits at `hold` while the motion is still coming, then plays on and loops", () => {
    const t = new Timeline(20);
    t.reset(40);
    t.hold = 16; // 40 frames so far, the last 24 may still change
    t.toggle();
    t.tick(1000);
    for (let now = 1100; now <= 2000; now += 100) t.tick(now); // 0.9 s = 18 frames
    expect(t.shown).toBe(16);
    expect(t.playing).toBe(true);
    t.extend(60);
    t.hold = null;
    expect(t.shown).toBe(16); // the playhead stays
    t.tick(2100);
    expect(t.shown).toBe(18);
    for (let now = 2200; now <= 4200; now += 100) t.tick(now); // past the end: loops
    expect(t.shown).toBeLessThan(60);
    t.extend(10);
    expect(t.frame).toBeLessThanOrEqual(9);
  });
});
