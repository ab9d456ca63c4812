import { describe, expect, it } from "vitest";
import { readFileSync } from "node:fs";
import { Euler, Quaternion, Vector3 } from "three";
import { motionBvh, motionJson, fileStem } from "../src/export";

const J = 22;
const parents = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19];
const names = parents.map((_, j) => `j${j}`);
// t2m offset directions x rough bone lengths: a rigid skeleton animated by smooth random rotations
const dirs = [[0,0,0],[1,0,0],[-1,0,0],[0,1,0],[0,-1,0],[0,-1,0],[0,1,0],[0,-1,0],[0,-1,0],[0,1,0],[0,0,1],[0,0,1],[0,1,0],[1,0,0],[-1,0,0],[0,0,1],[0,-1,0],[0,-1,0],[0,-1,0],[0,-1,0],[0,-1,0],[0,-1,0]];
const lengths = [0, 0.1, 0.11, 0.13, 0.39, 0.39, 0.14, 0.43, 0.43, 0.06, 0.14, 0.15, 0.22, 0.14, 0.14, 0.1, 0.13, 0.12, 0.26, 0.26, 0.27, 0.27];
const T = 30;
function rigidMotion(): number[][][] {
  const out: number[][][] = [];
  for (let t = 0; t < T; t++) {
    const G: Quaternion[] = [];
    const P: Vector3[] = [];
    parents.forEach((p, j) => {
      const local = new Quaternion().setFromEuler(new Euler(0.6 * Math.sin(0.2 * t + j), 0.5 * Math.cos(0.15 * t + 2 * j), 0.4 * Math.sin(0.1 * t - j)));
      if (p < 0) {
        P[j] = new Vector3(0.03 * t, 0.9 + 0.05 * Math.sin(t), 0.02 * t);
        G[j] = local;
      } else {
        P[j] = new Vector3(...(dirs[j] as [number, number, number])).multiplyScalar(lengths[j]).applyQuaternion(G[p]).add(P[p]);
        G[j] = G[p].clone().multiply(local);
      }
    });
    out.push(P.map((v) => [v.x, v.y, v.z]));
  }
  return out;
}
const joints = rigidMotion();
const motion = { text: "a person waves", seed: 3, tokens: [1, 2, 3, 4, 5, 6], frames: T, joints: Float32Array.from(joints.flat(2)) };

/** Minimal BVH reader + forward kinematics: joint world positions per frame. */
function forwardKinematics(bvh: string): { names: string[]; positions: Vector3[][] } {
  const lines = bvh.split("\n").map((l) => l.trim());
  const nodes: { name: string; parent: number; offset: Vector3; channels: string[] }[] = [];
  const stack: number[] = [];
  let i = 0;
  let pendingEnd = false;
  for (; lines[i] !== "MOTION"; i++) {
    const [kw, ...rest] = lines[i].split(/\s+/);
    if (kw === "ROOT" || kw === "JOINT") nodes.push({ name: rest[0], parent: stack[stack.length - 1] ?? -1, offset: new Vector3(), channels: [] });
    else if (kw === "End") pendingEnd = true;
    else if (kw === "{") stack.push(pendingEnd ? -2 : nodes.length - 1);
    else if (kw === "}") {
      if (stack.pop() === -2) pendingEnd = false;
    } else if (kw === "OFFSET" && !pendingEnd) nodes[nodes.length - 1].offset.set(...(rest.map(Number) as [number, number, number]));
    else if (kw === "CHANNELS") nodes[nodes.length - 1].channels = rest.slice(1);
  }
  const frames = Number(lines[i + 1].split(":")[1]);
  const positions: Vector3[][] = [];
  for (let t = 0; t < frames; t++) {
    const vals = lines[i + 3 + t].split(" ").map(Number);
    let c = 0;
    const G: Quaternion[] = [];
    const P: Vector3[] = [];
    nodes.forEach((n, k) => {
      const pos = new Vector3();
      const rot: Record<string, number> = {};
      for (const ch of n.channels) {
        const v = vals[c++];
        if (ch === "Xposition") pos.x = v;
        else if (ch === "Yposition") pos.y = v;
        else if (ch === "Zposition") pos.z = v;
        else rot[ch[0]] = (v * Math.PI) / 180;
      }
      const local = new Quaternion().setFromEuler(new Euler(rot.X, rot.Y, rot.Z, "ZYX")); // channels Z, Y, X
      if (n.parent < 0) {
        P[k] = pos.add(n.offset);
        G[k] = local;
      } else {
        P[k] = n.offset.clone().applyQuaternion(G[n.parent]).add(P[n.parent]);
        G[k] = G[n.parent].clone().multiply(local);
      }
    });
    positions.push(P);
  }
  return { names: nodes.map((n) => n.name), positions };
}

describe("motionBvh", () => {
  const bvh = motionBvh(motion, 20, parents, names);
  it("writes a hierarchy of every joint and one frame line per frame", () => {
    expect(bvh.startsWith("HIERARCHY\nROOT j0\n")).toBe(true);
    expect(bvh).toContain(`Frames: ${T}\nFrame Time: 0.050000\n`);
    const motionLines = bvh.trim().split("\n").slice(bvh.split("\n").indexOf("MOTION") + 3);
    expect(motionLines.length).toBe(T);
    for (const l of motionLines) expect(l.split(" ").length).toBe(6 + 3 * (J - 1));
  });
  it("forward kinematics of the BVH gives back the joint positions", () => {
    const fk = forwardKinematics(bvh);
    expect([...fk.names].sort()).toEqual([...names].sort());
    let worst = 0;
    let sum = 0;
    for (let t = 0; t < T; t++) fk.names.forEach((n, k) => {
      const j = Number(n.slice(1));
      const d = fk.positions[t][k].distanceTo(new Vector3(...(joints[t][j] as [number, number, number])));
      worst = Math.max(worst, d);
      sum += d;
    });
    // a rigid skeleton comes back exactly (up to the 6 decimals written)
    expect(worst).toBeLessThan(1e-4);
    expect(sum).toBeGreaterThan(0);
  });
});

describe("motionBvh with the rig (the app's t2m motions)", () => {
  const py = JSON.parse(readFileSync(new URL("./fixtures/python.json", import.meta.url), "utf8"));
  const t2mNames = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"];
  for (const c of py.motion.cases) {
    it(`re-reading it gives the joints back within 1 mm: ${c.text}`, () => {
      const Tc = c.shape[0];
      const jc = Float32Array.from(c.joints);
      const bvh = motionBvh({ text: c.text, seed: c.seed, tokens: [], frames: Tc, joints: jc }, 20, parents, t2mNames, py.motion.rig);
      const fk = forwardKinematics(bvh);
      let worst = 0;
      for (let t = 0; t < Tc; t++) fk.names.forEach((n, k) => {
        const j = t2mNames.indexOf(n);
        worst = Math.max(worst, fk.positions[t][k].distanceTo(new Vector3(jc[(t * J + j) * 3], jc[(t * J + j) * 3 + 1], jc[(t * J + j) * 3 + 2])));
      });
      expect(worst).toBeLessThan(1e-3);
      // the offsets are the rig's rest offsets (the skeleton's bone lengths)
      expect(bvh).toContain(`JOINT left_knee\n`);
      const knee = py.motion.rig.rest_offsets[4].map((v: number) => (Math.abs(v) < 5e-7 ? "0" : v.toFixed(6))).join(" ");
      expect(bvh).toContain(`OFFSET ${knee}`);
    });
  }
});

describe("motionJson", () => {
  it("has Python's fields {text, seed, fps, tokens, frames, skeleton, backend, sampling, joints (T, J, 3)}", () => {
    const j = JSON.parse(motionJson(motion, { fps: 20, J, skeleton: "t2m", sampling: { top_k: 0 } }));
    expect(Object.keys(j)).toEqual(["text", "seed", "fps", "tokens", "frames", "skeleton", "backend", "sampling", "joints"]);
    expect(j.frames).toBe(T);
    expect(j.joints.length).toBe(T);
    expect(j.joints[0].length).toBe(J);
    expect(j.joints[5][7][1]).toBeCloseTo(joints[5][7][1], 4);
  });
  it("adds residual_codes after tokens with a residual generator, as attt2m generate does", () => {
    const residualCodes = motion.tokens.map((c: number) => [c, 1, 2]);
    const j = JSON.parse(motionJson({ ...motion, residualCodes }, { fps: 20, J, skeleton: "t2m", sampling: { top_k: 0 } }));
    expect(Object.keys(j).slice(0, 5)).toEqual(["text", "seed", "fps", "tokens", "residual_codes"]);
    expect(j.residual_codes).toEqual(residualCodes);
    expect(Object.keys(JSON.parse(motionJson({ ...motion, residualCodes: null }, { fps: 20, J, skeleton: "t2m", sampling: {} })))).not.toContain("residual_codes");
  });
  it("names files after the prompt and seed", () => {
    expect(fileStem("A person <waves>!", 3)).toBe("a-person-waves-seed3");
    expect(fileStem("😀", 1)).toBe("motion-seed1");
  });
});
