// The mannequin (web/src/body.ts) on synthetic motions: a made-up t2m rig (rest offsets in the
// t2m layout: faces +z, left +x, up +y), joints by forward kinematics from known rotations
// (p[c] = p[parent] + R[parent] · rest_offsets[c]; a leaf's frame is its parent's).
import { describe, expect, it } from "vitest";
import { existsSync, readFileSync } from "node:fs";
import * as THREE from "three";
import { Body, SIDE_COLOURS, sideOf, type BodySkeleton } from "../src/body";
import { jointRotations, type Rig } from "../src/kinematics";

const NAMES = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"];
const PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19];
const CHAIN = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15], [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]];
const OFFSETS = [
  [0, 0, 0], [0.103, -0.05, 0], [-0.11, -0.05, 0], [0, 0.13, -0.01], [0, -0.39, 0], [0, -0.39, 0], [0, 0.14, 0.01], [0, -0.43, -0.02], [0, -0.43, -0.02], [0, 0.057, 0],
  [0, -0.05, 0.135], [0, -0.05, 0.14], [0, 0.22, -0.02], [0.08, 0.11, 0], [-0.08, 0.11, 0], [0, 0.1, 0.03], [0.13, 0, 0], [-0.12, 0, 0], [0, -0.257, 0], [0, -0.263, 0], [0, -0.266, 0], [0, -0.27, 0],
];
const J = NAMES.length;
const T2M: BodySkeleton = { parents: PARENTS, joint_names: NAMES, kinematic_chain: CHAIN, rig: { rest_offsets: OFFSETS } };
const at = (n: string) => NAMES.indexOf(n);

/** FK joints (T, J, 3) of `offsets` with seeded random rotations (frame 0: the rest pose). */
function fkJoints(offsets: number[][], T: number, seed: number): Float32Array {
  let s = seed;
  const rand = () => ((s = (s * 16807) % 2147483647) / 2147483647);
  const out = new Float32Array(T * J * 3);
  for (let t = 0; t < T; t++) {
    const R: THREE.Matrix4[] = [];
    const p: THREE.Vector3[] = [];
    for (let j = 0; j < J; j++) {
      R.push(t === 0 ? new THREE.Matrix4() : randomRotation(rand));
      p.push(PARENTS[j] < 0 ? new THREE.Vector3(0, 0.95, 0) : new THREE.Vector3(...(offsets[j] as [number, number, number])).applyMatrix4(R[PARENTS[j]]).add(p[PARENTS[j]]));
      out.set(p[j].toArray(), (t * J + j) * 3);
    }
  }
  return out;
}

/** A seeded random rotation (unit quaternion from 4 uniforms). */
function randomRotation(rand: () => number): THREE.Matrix4 {
  const q = new THREE.Quaternion(rand() - 0.5, rand() - 0.5, rand() - 0.5, rand() - 0.5).normalize();
  return new THREE.Matrix4().makeRotationFromQuaternion(q);
}

/** Frames of joints (T, J, 3) and rotations (T, J, 9) by FK: frame 0 the rest pose (identity),
 * later frames every non-leaf joint turned at random (global rotations), a leaf by its parent's. */
function motion(T: number, seed = 1): { joints: Float32Array; rots: Float64Array } {
  let s = seed;
  const rand = () => ((s = (s * 16807) % 2147483647) / 2147483647);
  const joints = new Float32Array(T * J * 3);
  const rots = new Float64Array(T * J * 9);
  const leaf = NAMES.map((_, j) => !PARENTS.includes(j));
  for (let t = 0; t < T; t++) {
    const R: THREE.Matrix4[] = [];
    for (let j = 0; j < J; j++) R.push(t === 0 ? new THREE.Matrix4() : leaf[j] ? R[PARENTS[j]] : randomRotation(rand));
    const p: THREE.Vector3[] = [];
    for (let j = 0; j < J; j++) {
      p.push(PARENTS[j] < 0 ? new THREE.Vector3(0.3 * t, 0.95, -0.2) : new THREE.Vector3(...(OFFSETS[j] as [number, number, number])).applyMatrix4(R[PARENTS[j]]).add(p[PARENTS[j]]));
      joints.set([p[j].x, p[j].y, p[j].z], (t * J + j) * 3);
      const e = R[j].elements; // column-major
      rots.set([e[0], e[4], e[8], e[1], e[5], e[9], e[2], e[6], e[10]], (t * J + j) * 9);
    }
  }
  return { joints, rots };
}

const jointAt = (joints: Float32Array, t: number, j: number) => new THREE.Vector3(joints[(t * J + j) * 3], joints[(t * J + j) * 3 + 1], joints[(t * J + j) * 3 + 2]);
const rotAt = (rots: Float64Array, t: number, j: number) => {
  const r = rots.subarray((t * J + j) * 9, (t * J + j) * 9 + 9);
  return new THREE.Matrix4().set(r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0, 0, 0, 0, 1);
};
const seg = (b: Body, name: string) => {
  const s = b.segments.find((x) => x.name === name);
  if (!s) throw new Error(`no segment ${name}: ${b.segments.map((x) => x.name).join(", ")}`);
  return s;
};
const world = (m: THREE.Mesh, x: number, y: number, z: number) => new THREE.Vector3(x, y, z).applyMatrix4(m.matrix);
/** where world point v is in the segment's unit shape (|result| <= 1: inside the ellipsoid) */
const inShape = (m: THREE.Mesh, v: THREE.Vector3) => v.clone().applyMatrix4(m.matrix.clone().invert());
const expectClose = (a: THREE.Vector3, b: THREE.Vector3, tol = 1e-5) => expect(a.distanceTo(b), `${a.toArray()} vs ${b.toArray()}`).toBeLessThan(tol);

describe("Body: a mannequin posed by the joints' rotations", () => {
  const { joints, rots } = motion(3);

  it("has every part of the brief, sided by name, and leaves out the bones another shape covers", () => {
    const b = new Body(T2M);
    expect(b.rigid).toBe(true);
    const names = b.segments.map((s) => s.name).sort();
    for (const n of ["pelvis", "torso_spine1", "torso_spine2", "torso_spine3", "chest", "bone:head", "head", "nose", "left_eye", "right_eye", "left_hand", "right_hand", "left_foot", "right_foot"]) expect(names).toContain(n);
    for (const s of ["left", "right"]) for (const j of ["shoulder", "elbow", "wrist", "knee", "ankle"]) expect(names).toContain(`bone:${s}_${j}`); // upper arm = bone:X_elbow ...
    for (const n of ["bone:left_hip", "bone:neck", "bone:left_collar", "bone:left_foot"]) expect(names).not.toContain(n);
    const colour = (n: string) => (seg(b, n).mesh.material as THREE.MeshStandardMaterial).color.getHex();
    expect(colour("left_hand")).toBe(SIDE_COLOURS.left);
    expect(colour("bone:left_knee")).toBe(SIDE_COLOURS.left);
    expect(colour("right_foot")).toBe(SIDE_COLOURS.right);
    expect(colour("chest")).toBe(SIDE_COLOURS.centre);
    const [l, r] = [new THREE.Color(SIDE_COLOURS.left), new THREE.Color(SIDE_COLOURS.right)];
    expect(l.b).toBeGreaterThan(l.r); // left blue-ish
    expect(r.r).toBeGreaterThan(r.b); // right orange-ish
    expect(b.segments.every((s) => s.mesh.castShadow === (s.side !== "face"))).toBe(true);
  });

  for (const [label, t] of [["the rest pose", 0], ["a rotated pose", 1], ["another rotated pose", 2]] as const) {
    it(`${label}: each bone capsule (limbs, neck, abdomen) runs from its parent joint to its joint`, () => {
      const b = new Body(T2M);
      b.pose(joints, t, rots);
      const caps = b.segments.filter((s) => s.mesh.geometry instanceof THREE.CapsuleGeometry);
      expect(caps.map((s) => s.name).filter((n) => !n.startsWith("bone:"))).toEqual(["torso_spine1", "torso_spine2", "torso_spine3"]);
      expect(caps.length).toBe(14);
      for (const s of caps) {
        const h = (s.mesh.geometry as THREE.CapsuleGeometry).parameters.height;
        expect(h).toBeCloseTo(new THREE.Vector3(...(OFFSETS[s.bone] as [number, number, number])).length(), 6);
        expectClose(world(s.mesh, 0, -h / 2, 0), jointAt(joints, t, PARENTS[s.bone]));
        expectClose(world(s.mesh, 0, h / 2, 0), jointAt(joints, t, s.bone));
      }
    });

    it(`${label}: torso, pelvis, chest, hands and feet sit on their joints`, () => {
      const b = new Body(T2M);
      b.pose(joints, t, rots);
      const p = (n: string) => jointAt(joints, t, at(n));
      for (const [name, from, to] of [["torso_spine1", "pelvis", "spine1"], ["torso_spine2", "spine1", "spine2"], ["torso_spine3", "spine2", "spine3"]]) {
        const m = seg(b, name).mesh;
        expectClose(world(m, 0, 0, 0), p(from).add(p(to)).multiplyScalar(0.5)); // centred on the bone
        const axis = world(m, 0, 1, 0).sub(world(m, 0, 0, 0)).normalize();
        expect(axis.dot(p(to).sub(p(from)).normalize())).toBeCloseTo(1, 6); // along it
        const across = world(m, 1, 0, 0).sub(world(m, 0, 0, 0)).length();
        const deep = world(m, 0, 0, 1).sub(world(m, 0, 0, 0)).length();
        expect(deep).toBeLessThan(0.9 * across); // flatter front to back than across
      }
      const pelvis = seg(b, "pelvis").mesh;
      for (const hip of ["left_hip", "right_hip", "pelvis"]) expect(inShape(pelvis, p(hip)).length()).toBeLessThan(1.05);
      const chest = seg(b, "chest").mesh;
      expect(inShape(chest, p("spine3")).length()).toBeLessThan(1);
      expect(inShape(chest, p("neck")).length()).toBeLessThan(1.05);
      for (const s of ["left", "right"]) {
        const foot = seg(b, `${s}_foot`).mesh;
        const [ankle, toe] = [p(`${s}_ankle`), p(`${s}_foot`)];
        const axis = world(foot, 0, 1, 0).sub(world(foot, 0, 0, 0)).normalize();
        expect(axis.dot(toe.clone().sub(ankle).normalize())).toBeCloseTo(1, 6); // ankle -> toe
        expect(inShape(foot, toe).length()).toBeLessThan(1); // the toe joint and the ankle inside
        expect(inShape(foot, ankle).length()).toBeLessThan(1);
        const hand = seg(b, `${s}_hand`).mesh;
        const [elbow, wrist] = [p(`${s}_elbow`), p(`${s}_wrist`)];
        const forearm = wrist.clone().sub(elbow).normalize();
        expectClose(world(hand, 0, 0, 0), wrist.clone().addScaledVector(forearm, 0.075)); // past the wrist along the forearm
      }
    });

    it(`${label}: the face looks along the head frame's +z, the left eye on its +x side`, () => {
      const b = new Body(T2M);
      b.pose(joints, t, rots);
      const R = rotAt(rots, t, at("head"));
      const fwd = new THREE.Vector3(0, 0, 1).applyMatrix4(R);
      const left = new THREE.Vector3(1, 0, 0).applyMatrix4(R);
      const centre = world(seg(b, "head").mesh, 0, 0, 0);
      const nose = world(seg(b, "nose").mesh, 0, 0, 0).sub(centre);
      expect(nose.clone().normalize().dot(fwd)).toBeGreaterThan(0.9);
      expect(world(seg(b, "left_eye").mesh, 0, 0, 0).sub(centre).dot(left)).toBeGreaterThan(0.02);
      expect(world(seg(b, "right_eye").mesh, 0, 0, 0).sub(centre).dot(left)).toBeLessThan(-0.02);
      if (t === 0) expect(nose.z).toBeGreaterThan(0.09); // at rest the body faces +z
    });
  }

  it("a rotation moves a segment with its joint frame, not only its bone (a turned head turns the face)", () => {
    const b = new Body(T2M);
    const r = new Float64Array(rots.subarray(0, J * 9)); // the rest pose's rotations
    const head = at("head");
    const yaw = new THREE.Matrix4().makeRotationY(Math.PI / 2).elements; // turn the head's frame to look at +x
    r.set([yaw[0], yaw[4], yaw[8], yaw[1], yaw[5], yaw[9], yaw[2], yaw[6], yaw[10]], head * 9);
    b.pose(joints, 0, r);
    const nose = world(seg(b, "nose").mesh, 0, 0, 0).sub(world(seg(b, "head").mesh, 0, 0, 0));
    expect(nose.x).toBeGreaterThan(0.09);
    expect(Math.abs(nose.z)).toBeLessThan(1e-6);
  });

  it("shares geometries and materials across segments and bodies", () => {
    const [a, b] = [new Body(T2M), new Body(T2M)];
    a.segments.forEach((s, k) => {
      expect(b.segments[k].mesh.geometry).toBe(s.mesh.geometry);
      expect(b.segments[k].mesh.material).toBe(s.mesh.material);
    });
    const ellipsoids = a.segments.filter((s) => !(s.mesh.geometry instanceof THREE.CapsuleGeometry));
    expect(ellipsoids.length).toBeGreaterThan(8);
    expect(new Set(ellipsoids.map((s) => s.mesh.geometry)).size).toBe(1); // one unit sphere, scaled
    expect(new Set(a.segments.map((s) => s.mesh.material)).size).toBe(4); // left, right, centre, face
    expect(seg(a, "bone:left_knee").mesh.geometry).toBe(seg(a, "bone:right_knee").mesh.geometry); // equal lengths: one capsule
  });

  it("translucent (over the skeleton) swaps in see-through materials and back", () => {
    const b = new Body(T2M);
    const before = seg(b, "chest").mesh.material as THREE.MeshStandardMaterial;
    b.translucent = true;
    const m = seg(b, "chest").mesh.material as THREE.MeshStandardMaterial;
    expect(m.transparent && m.opacity < 1 && !m.depthWrite).toBe(true);
    expect(m.color.getHex()).toBe(before.color.getHex());
    b.translucent = false;
    expect(seg(b, "chest").mesh.material).toBe(before);
  });
});

describe("Body: the fallback without rotations", () => {
  const check = (b: Body, joints: Float32Array, parents: number[], t: number, JJ: number) => {
    expect(b.bones.length).toBe(parents.filter((p) => p >= 0).length);
    for (const s of b.bones) {
      const p = new THREE.Vector3(...joints.subarray((t * JJ + parents[s.bone]) * 3, (t * JJ + parents[s.bone]) * 3 + 3));
      const c = new THREE.Vector3(...joints.subarray((t * JJ + s.bone) * 3, (t * JJ + s.bone) * 3 + 3));
      expectClose(world(s.mesh, 0, 0, 0), p.clone().add(c).multiplyScalar(0.5));
      const tip = world(s.mesh, 0, 1, 0).sub(world(s.mesh, 0, 0, 0));
      expect(tip.clone().normalize().dot(c.clone().sub(p).normalize())).toBeCloseTo(1, 5); // along the bone
      expect(tip.length()).toBeGreaterThanOrEqual(p.distanceTo(c) / 2); // reaching both joints
    }
  };

  it("a rig but no rotations: an ellipsoid per bone between its joints, the rigid segments hidden", () => {
    const { joints } = motion(2);
    const b = new Body(T2M);
    b.pose(joints, 1, null);
    expect(b.bones.every((s) => s.mesh.parent!.visible)).toBe(true);
    expect(b.segments.every((s) => !s.mesh.parent!.visible)).toBe(true);
    check(b, joints, PARENTS, 1, J);
  });

  it("a KIT skeleton (21 joints, MMM names, no rig): bones only, sided by the L / R names", () => {
    const names = ["root", "BP", "BT", "BLN", "BUN", "LS", "LE", "LW", "RS", "RE", "RW", "LH", "LK", "LA", "LMrot", "LF", "RH", "RK", "RA", "RMrot", "RF"];
    const parents = [-1, 0, 1, 2, 3, 3, 5, 6, 3, 8, 9, 0, 11, 12, 13, 14, 0, 16, 17, 18, 19];
    const b = new Body({ parents, joint_names: names, kinematic_chain: [[0, 11, 12, 13, 14, 15], [0, 16, 17, 18, 19, 20], [0, 1, 2, 3, 4], [3, 5, 6, 7], [3, 8, 9, 10]] });
    expect(b.rigid).toBe(false);
    expect(b.segments).toEqual([]);
    const joints = new Float32Array(2 * 21 * 3).map((_, k) => Math.sin(k * 1.7) * 0.5);
    b.pose(joints, 1, null);
    check(b, joints, parents, 1, 21);
    const side = (n: string) => b.bones.find((s) => s.name === `bone:${n}`)!.side;
    expect([side("LE"), side("RK"), side("BT")]).toEqual(["left", "right", "centre"]);
    expect([sideOf("left_wrist"), sideOf("right_hip"), sideOf("LMrot"), sideOf("spine1"), sideOf("BLN")]).toEqual(["left", "right", "left", "centre", "centre"]);
  });

  it("a rig of the wrong shape is not used", () => {
    expect(new Body({ ...T2M, rig: { rest_offsets: OFFSETS.slice(1) } }).rigid).toBe(false);
    expect(new Body({ ...T2M, rig: { rest_offsets: OFFSETS.map((o, j) => (j === 3 ? [NaN, 0, 0] : o)) } }).rigid).toBe(false);
  });
});

describe("Body with kinematics.ts: rotations solved from the joints", () => {
  const shipped = new URL("../../public/models/manifest.json", import.meta.url);
  const rigs: [string, Rig][] = [["a made-up t2m rig", { rest_offsets: OFFSETS, frames: [[0, 2, 1, 0, 3], [9, 14, 13, 9, 12]], legs: [], blend_frames: 1, blend_height_frames: 1, hold_height: 0, hold_radius: 0, smoothing: [1] }]];
  const m = existsSync(shipped) ? JSON.parse(readFileSync(shipped, "utf8")) : null;
  if (m?.skeleton?.rig && m.skeleton.name === "t2m") rigs.push(["the shipped manifest's rig", m.skeleton.rig]);
  for (const [label, rig] of rigs)
    it(`${label}: jointRotations of an FK motion put every bone capsule on its joints`, () => {
      const T = 4;
      const joints = fkJoints(rig.rest_offsets, T, 7);
      const rots = jointRotations(joints, T, PARENTS, rig);
      const b = new Body({ ...T2M, rig });
      for (let t = 0; t < T; t++) {
        b.pose(joints, t, rots);
        for (const s of b.segments.filter((x) => x.mesh.geometry instanceof THREE.CapsuleGeometry)) {
          const h = (s.mesh.geometry as THREE.CapsuleGeometry).parameters.height;
          expectClose(world(s.mesh, 0, -h / 2, 0), jointAt(joints, t, PARENTS[s.bone]), 1e-4);
          expectClose(world(s.mesh, 0, h / 2, 0), jointAt(joints, t, s.bone), 1e-4);
        }
      }
    });
});
