import { describe, expect, it } from "vitest";
import { readFileSync, existsSync } from "node:fs";
import { groundFeet, motionJoints, recoverJoints } from "../src/recovery";
import { forwardKinematics, jointRotations } from "../src/kinematics";
import { parseManifest } from "../src/manifest";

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
  it("equals Python's attt2m.motion.features.recover_joints on synthetic features", () => {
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

function checkGrounded(features: number[][], grounded: number[][][], g: Parameters<typeof groundFeet>[5]): number {
  const T = features.length;
  const D = features[0].length;
  const J = grounded[0].length;
  const f = features.flat();
  return maxAbsDiff(groundFeet(recoverJoints(f, T, D, J), f, T, D, J, g), grounded.flat(2));
}

describe("groundFeet", () => {
  const py = JSON.parse(readFileSync(new URL("./fixtures/python.json", import.meta.url), "utf8"));
  it("equals Python's attt2m.motion.features.ground_feet bit for bit on synthetic features", () => {
    const r = py.recovery;
    // the fixture grounds some frames and interpolates others, so it really moves the joints
    expect(maxAbsDiff(r.joints.flat(2), r.grounded.flat(2))).toBeGreaterThan(1e-3);
    expect(checkGrounded(r.features, r.grounded, r.grounding)).toBe(0);
  });
  const golden = new URL("../../public/models/golden.json", import.meta.url);
  it.skipIf(!existsSync(golden))("equals golden.json's grounded recovery (the shipped model, the manifest's parameters)", () => {
    const g = JSON.parse(readFileSync(golden, "utf8"));
    const mf = parseManifest(JSON.parse(readFileSync(new URL("../../public/models/manifest.json", import.meta.url), "utf8")));
    expect(checkGrounded(g.recovery.features, g.recovery.grounded, mf.skeleton.grounding)).toBe(0);
  });
  it("leaves joints alone when no foot is in contact, and checks sizes", () => {
    const r = py.recovery;
    const T = r.features.length;
    const D = r.features[0].length;
    const J = r.joints[0].length;
    const f = (r.features as number[][]).flat();
    for (const d of r.grounding.contact_dims) for (let t = 0; t < T; t++) f[t * D + d] = 0;
    const joints = recoverJoints(f, T, D, J);
    expect(Array.from(groundFeet(joints, f, T, D, J, r.grounding))).toEqual(Array.from(joints));
    expect(() => groundFeet(joints.subarray(3), f, T, D, J, r.grounding)).toThrow(/groundFeet/);
  });
});

describe("motionJoints (the rigid skeleton and the foot lock)", () => {
  const py = JSON.parse(readFileSync(new URL("./fixtures/python.json", import.meta.url), "utf8"));
  const mf = parseManifest(JSON.parse(readFileSync(new URL("../../public/models/manifest.json", import.meta.url), "utf8")));
  const skel = { ...mf.skeleton, rig: py.motion.rig, grounding: py.motion.grounding };
  for (const c of py.motion.cases) {
    it(`equals Python's motion_joints bit for bit: ${c.text}`, () => {
      const [T, D] = c.shape;
      const got = motionJoints(Float32Array.from(c.features), T, D, skel);
      expect(Array.from(got)).toEqual(Array.from(Float32Array.from(c.joints)));
      const J = skel.n_joints;
      // the bones keep the rig's lengths in every frame
      for (let t = 0; t < T; t++) {
        for (let j = 1; j < J; j++) {
          const p = skel.parents[j];
          const d = [0, 1, 2].map((i) => got[(t * J + j) * 3 + i] - got[(t * J + p) * 3 + i]);
          const want = Math.hypot(...(py.motion.rig.rest_offsets[j] as number[]));
          expect(Math.abs(Math.hypot(...d) - want)).toBeLessThan(1e-5);
        }
      }
    });
    it(`jointRotations equals Python's joint_rotations and its forward kinematics gives the joints back: ${c.text}`, () => {
      const [T] = c.shape;
      const J = skel.n_joints;
      const joints = Float32Array.from(c.joints);
      const G = jointRotations(joints, T, skel.parents, py.motion.rig);
      const want: number[] = c.rotations;
      c.rotation_frames.forEach((f: number, k: number) => {
        expect(Array.from(G.subarray(f * J * 9, (f + 1) * J * 9))).toEqual(want.slice(k * J * 9, (k + 1) * J * 9));
      });
      expect(maxAbsDiff(forwardKinematics(G, joints, T, skel.parents, py.motion.rig), joints)).toBeLessThan(1e-5);
    });
  }
  const golden = new URL("../../public/models/golden.json", import.meta.url);
  it.skipIf(!existsSync(golden))("equals golden.json's recovery.motion (the manifest's rig)", () => {
    const g = JSON.parse(readFileSync(golden, "utf8"));
    const T = g.recovery.features.length;
    const D = g.recovery.features[0].length;
    expect(maxAbsDiff(motionJoints(g.recovery.features.flat(), T, D, mf.skeleton), g.recovery.motion.flat(2))).toBe(0);
  });
  it("a skeleton without a rig keeps recovery and grounding", () => {
    const r = py.recovery;
    const T = r.features.length;
    const D = r.features[0].length;
    const got = motionJoints(r.features.flat(), T, D, { ...mf.skeleton, rig: null, grounding: r.grounding });
    expect(maxAbsDiff(got, r.grounded.flat(2))).toBe(0);
  });
});
