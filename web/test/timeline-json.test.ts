// A timeline's JSON download (export.ts timelineJson): attt2m generate --then's fields in its
// order, the whole motion's, then `segments` (docs/contract.md "Timeline").
import { describe, expect, it } from "vitest";
import { motionJson, timelineJson } from "../src/export";

describe("timelineJson", () => {
  it("is motionJson's fields for the whole motion, then segments, then the joints", () => {
    const J = 2;
    const joints = Float32Array.from({ length: 12 * J * 3 }, (_, i) => i / 7);
    const m = { text: "walk", seed: 3, tokens: [1, 2, 3], frames: 12, joints };
    const meta = { fps: 20, J, skeleton: "t2m", sampling: { temperature: 0.7, top_k: 0, min_codes: 1, max_codes: 49, guidance: 1 } };
    const segments = [{ text: "walk", seconds: null, start_frame: 0, end_frame: 8, tokens: [1, 2] }, { text: "jump", seconds: 0.4, start_frame: 8, end_frame: 12, tokens: [3] }];
    const j = JSON.parse(timelineJson(m, meta, segments));
    expect(Object.keys(j)).toEqual(["text", "seed", "fps", "tokens", "frames", "skeleton", "backend", "sampling", "segments", "joints"]);
    expect(j.segments).toEqual(segments);
    const plain = JSON.parse(motionJson(m, meta));
    expect(j.joints).toEqual(plain.joints);
    expect({ ...j, segments: undefined }).toEqual({ ...plain, segments: undefined });
    expect(Object.keys(plain)).not.toContain("segments"); // a plain prompt's JSON has none
  });
});
