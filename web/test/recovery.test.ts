import { describe, expect, it } from "vitest";
import { readFileSync, existsSync } from "node:fs";
import { recoverJoints } from "../src/recovery";

function maxAbsDiff(a: ArrayLike<number>, b: ArrayLike<number>): number {
  expect(a.length).toBe(b.length);
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

function check(features: number[][], joints: number[][][]): number {
  const T = features.length;
  const D = features[0].length;
  const J = joints[0].length;
  const got = recoverJoints(features.flat(), T, D, J);
  return maxAbsDiff(got, joints.flat(2));
}

describe("recoverJoints", () => {
  it("equals Python's attt2m.features.recover_joints on synthetic features", () => {
    const py = JSON.parse(readFileSync(new URL("./fixtures/python.json", import.meta.url), "utf8"));
    expect(check(py.recovery.features, py.recovery.joints)).toBeLessThan(1e-5);
  });
  const golden = new URL("../../public/models/golden.json", import.meta.url);
  it.skipIf(!existsSync(golden))("equals golden.json's recovery fixture (written by the export)", () => {
    const g = JSON.parse(readFileSync(golden, "utf8"));
    expect(check(g.recovery.features, g.recovery.joints)).toBeLessThan(1e-4);
  });
  it("rejects features of the wrong size", () => {
    expect(() => recoverJoints(new Float32Array(10), 2, 263, 22)).toThrow(/T\*D/);
    expect(() => recoverJoints(new Float32Array(20), 2, 10, 22)).toThrow(/too small/);
  });
});
