// The timeline's rules (src/continuation.ts) against Python's (fixtures/timeline.json, written by
// make_timeline_fixture.py from attt2m.models.sample and attt2m.runtime.generate): seeds, lengths,
// prefix plans, the decode splice bit for bit, and which segments a bad timeline names.
import { describe, expect, it } from "vitest";
import { readFileSync } from "node:fs";
import { checkTimeline, finalFrames, parseSeconds, segmentAt, segmentPlan, segmentPrefix, segmentSeed, secondsToCodes, spliceSegment, MAX_SEGMENTS } from "../src/continuation";

const fx = JSON.parse(readFileSync(new URL("./fixtures/timeline.json", import.meta.url), "utf8"));

describe("timeline rules, as Python's", () => {
  it("segment seeds: (seed + k * 0x9E3779B9) mod 2^32, the seed itself for segment 0", () => {
    for (const [s, k, want] of fx.rules.seeds as [number, number, number][]) expect(segmentSeed(s, k), `seed ${s}, segment ${k}`).toBe(want);
    expect(segmentSeed(5, 0)).toBe(5);
  });

  it("lengths in codes: floor(s * fps / 4 + 0.5) within 1..49", () => {
    for (const [s, fps, want] of fx.rules.seconds as [number, number, number][]) expect(secondsToCodes(s, fps, 4, 49), `${s} s at ${fps} fps`).toBe(want);
  });

  it("prefix plans: L and the code limits of every segment_plan case", () => {
    for (const [n, c, mn, L, lo, hi] of fx.rules.plans as [number, number | null, number, number, number, number][]) {
      expect(segmentPlan(n, c, 49, mn), `stream ${n}, codes ${c}, min ${mn}`).toEqual({ prefix: L, minCodes: lo, maxCodes: hi });
    }
    expect(() => segmentPlan(3, 50, 49, 1)).toThrow(/outside 1\.\.49/);
    expect(segmentPrefix([1, 2, 3, 4], 2, 99)).toEqual([3, 4, 99]);
    expect(segmentPrefix([1, 2, 3, 4], 0, 99)).toEqual([]);
  });

  it("the decode splice: replaced and blended frames bit for bit with decode_timeline", () => {
    const D = fx.splice.D as number;
    for (const c of fx.splice.cases as { codes: number[][]; calls: number[][]; features: number[]; bounds: [number, number][] }[]) {
      let motion: Float32Array | null = null;
      let stream: number[] = [];
      const bounds: [number, number][] = [];
      c.codes.forEach((codes, k) => {
        const C = Math.min(12, stream.length);
        const r = spliceSegment(motion, Float32Array.from(c.calls[k]), C, codes.length, D);
        motion = r.features;
        bounds.push([r.start, r.end]);
        stream = [...stream, ...codes];
      });
      expect(bounds).toEqual(c.bounds);
      expect(Array.from(motion!)).toEqual(Array.from(Float32Array.from(c.features)));
    }
  });

  it("bad timelines name the segments Python's check_timeline names", () => {
    for (const c of fx.rules.checks as { segments: [string, number | null][]; message: string | null }[]) {
      const problems = checkTimeline(c.segments.map(([text, s]) => ({ text, length: s === null ? "" : String(s) })));
      const named = (m: string) => new Set([...m.matchAll(/segment (\d+)/g)].map((x) => x[1]));
      if (c.message === null) expect(problems).toEqual([]);
      else expect(named(problems.map((p) => p.message).join("; ")), c.message).toEqual(named(c.message));
    }
  });

  it("names every problem with its segment and keeps the others out", () => {
    const p = checkTimeline([{ text: "walk", length: "" }, { text: "jump", length: "12" }, { text: "  ", length: "2" }, { text: "wave", length: "abc" }]);
    expect(p.map((x) => x.segment)).toEqual([1, 2, 3]);
    expect(p[0].message).toBe("segment 2 (“jump”): length 12 s is outside 0.4-9.8 s");
    expect(p[1].message).toBe("segment 3 is empty: type what the figure does");
    expect(p[2].message).toContain("segment 4 (“wave”): length “abc” is not a number of seconds");
    const many = checkTimeline(Array.from({ length: 9 }, (_, k) => ({ text: `step ${k}`, length: "" })));
    expect(many).toEqual([{ segment: MAX_SEGMENTS, message: "9 segments: a timeline holds at most 8 (about 60 s); remove 1 from segment 9 (“step 8”) on" }]);
    expect(checkTimeline([])[0].message).toContain("at least one segment");
  });

  it("lengths as typed, segments under a frame, the frames a coming segment may rewrite", () => {
    expect([parseSeconds(""), parseSeconds(" auto "), parseSeconds("2"), parseSeconds("2.5"), parseSeconds(".5"), parseSeconds("1e1"), parseSeconds("2 s"), parseSeconds("x")]).toEqual([null, null, 2, 2.5, 0.5, 10, "bad", "bad"]);
    const b = [{ start: 0, end: 144 }, { start: 144, end: 184 }, { start: 184, end: 196 }];
    expect([0, 143, 144, 183, 184, 195, 999].map((f) => segmentAt(b, f))).toEqual([0, 0, 1, 1, 2, 2, 2]);
    expect(segmentAt([], 3)).toBe(-1);
    expect([finalFrames(144), finalFrames(10)]).toEqual([120, 0]);
  });
});
