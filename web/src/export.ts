// Downloads: the motion as BVH (an armature Blender imports) and as JSON joint positions
// ({text, seed, fps, tokens, joints}, like the Python generate JSON; residual_codes too with a residual generator).
import { Euler, Matrix4, Quaternion, Vector3 } from "three";
import { jointRotations, type Rig } from "./kinematics";

export interface ExportMotion {
  text: string;
  seed: number;
  tokens: number[];
  residualCodes?: number[][] | null; // a residual generator's every-layer codes (M x (1 + R))
  frames: number;
  joints: Float32Array; // (T, J, 3)
}

export interface JsonMeta {
  fps: number;
  J: number;
  skeleton: string;
  sampling: Record<string, number>;
}

/** The same fields as Python's `attt2m generate --out motion.json`, joints rounded to 5 decimals. */
export function motionJson(m: ExportMotion, meta: JsonMeta): string {
  const J = meta.J;
  const r = (v: number): number => Math.round(v * 1e5) / 1e5;
  const joints = Array.from({ length: m.frames }, (_, t) => Array.from({ length: J }, (_, j) => [0, 1, 2].map((c) => r(m.joints[(t * J + j) * 3 + c]))));
  const layers = m.residualCodes ? { residual_codes: m.residualCodes } : {}; // as attt2m generate: only with a residual generator
  return JSON.stringify({ text: m.text, seed: m.seed, fps: meta.fps, tokens: m.tokens, ...layers, frames: m.frames, skeleton: meta.skeleton, backend: "onnxruntime-web", sampling: meta.sampling, joints });
}

/** One segment of a timeline in the JSON (docs/contract.md "Timeline"). */
export interface JsonSegment {
  text: string;
  seconds: number | null; // the length asked for; null = the model decided
  start_frame: number;
  end_frame: number;
  tokens: number[];
  residual_codes?: number[][]; // with a residual generator: its every-layer rows
}

/** A timeline's JSON, as `attt2m generate ... --then ... --out m.json` writes it: motionJson's
 * fields for the whole motion (text = segment 1's prompt, tokens = every segment's codes), then
 * `segments`, then the joints. */
export function timelineJson(m: ExportMotion, meta: JsonMeta, segments: JsonSegment[]): string {
  const { joints, ...rest } = JSON.parse(motionJson(m, meta)) as Record<string, unknown>;
  return JSON.stringify({ ...rest, segments, joints });
}

/**
 * BVH of the motion. With the skeleton's rig (t2m): the rig's rest offsets and the rigid skeleton's
 * rotations (kinematics.ts jointRotations), so re-reading the file gives the joints back (Python's
 * attt2m.motion.bvh does the same). Without one: the first frame's pose (mean bone lengths) as the
 * rest pose, each joint's rotation turning its rest child directions onto the current ones (a
 * swing for one child, a two-vector frame for several; leaves keep their parent's orientation).
 * Channels: root position, then Z, Y, X rotations (intrinsic, degrees) for every joint.
 */
export function motionBvh(m: ExportMotion, fps: number, parents: number[], names: string[], rig: Rig | null = null): string {
  const J = parents.length;
  const T = m.frames;
  const pos = (t: number, j: number, v = new Vector3()): Vector3 => v.fromArray(m.joints, (t * J + j) * 3);
  const children: number[][] = Array.from({ length: J }, () => []);
  parents.forEach((p, j) => p >= 0 && children[p].push(j));
  const { rest, globalRot } = rig ? rigRotations(m, parents, rig) : fittedRotations(m, parents, children, pos);

  const f = (v: number): string => (Math.abs(v) < 5e-7 ? "0" : v.toFixed(6));
  const lines: string[] = ["HIERARCHY"];
  const order: number[] = [];
  const emit = (j: number, depth: number): void => {
    const ind = "  ".repeat(depth);
    order.push(j);
    const o = rest[j];
    lines.push(`${ind}${depth === 0 ? "ROOT" : "JOINT"} ${names[j] ?? `joint${j}`}`, `${ind}{`, `${ind}  OFFSET ${f(o.x)} ${f(o.y)} ${f(o.z)}`);
    lines.push(`${ind}  CHANNELS ${depth === 0 ? "6 Xposition Yposition Zposition" : "3"} Zrotation Yrotation Xrotation`);
    if (children[j].length === 0) {
      const tip = rest[j].clone().normalize().multiplyScalar(0.05);
      lines.push(`${ind}  End Site`, `${ind}  {`, `${ind}    OFFSET ${f(tip.x)} ${f(tip.y)} ${f(tip.z)}`, `${ind}  }`);
    }
    children[j].forEach((c) => emit(c, depth + 1));
    lines.push(`${ind}}`);
  };
  emit(0, 0);
  lines.push("MOTION", `Frames: ${T}`, `Frame Time: ${(1 / fps).toFixed(6)}`);
  const e = new Euler();
  const q = new Quaternion();
  const deg = 180 / Math.PI;
  for (let t = 0; t < T; t++) {
    const G = globalRot(t);
    const vals: string[] = [];
    const r = pos(t, 0);
    vals.push(f(r.x), f(r.y), f(r.z));
    for (const j of order) {
      q.copy(G[j]);
      if (parents[j] >= 0) q.premultiply(G[parents[j]].clone().invert());
      e.setFromQuaternion(q, "ZYX");
      vals.push(f(e.z * deg), f(e.y * deg), f(e.x * deg));
    }
    lines.push(vals.join(" "));
  }
  return lines.join("\n") + "\n";
}

type Rotations = { rest: Vector3[]; globalRot: (t: number) => Quaternion[] };

/** The rig's rest offsets and the rigid skeleton's global rotations. */
function rigRotations(m: ExportMotion, parents: number[], rig: Rig): Rotations {
  const J = parents.length;
  const G = jointRotations(m.joints, m.frames, parents, rig);
  const mat = new Matrix4();
  return {
    rest: rig.rest_offsets.map((o) => new Vector3(o[0], o[1], o[2])),
    globalRot: (t) => Array.from({ length: J }, (_, j) => {
      const r = G.subarray((t * J + j) * 9, (t * J + j + 1) * 9);
      mat.set(r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0, 0, 0, 0, 1);
      return new Quaternion().setFromRotationMatrix(mat);
    }),
  };
}

/** Without a rig: the first frame's directions with mean lengths, and rotations fitted to them. */
function fittedRotations(m: ExportMotion, parents: number[], children: number[][], pos: (t: number, j: number, v?: Vector3) => Vector3): Rotations {
  const T = m.frames;
  const J = parents.length;
  const subtree = (j: number): number => 1 + children[j].reduce((s, c) => s + subtree(c), 0);
  const primary = children.map((c) => [...c].sort((a, b) => subtree(b) - subtree(a))); // primary child first
  const rest: Vector3[] = parents.map((p, j) => {
    if (p < 0) return new Vector3();
    let len = 0;
    for (let t = 0; t < T; t++) len += pos(t, j).sub(pos(t, p)).length() / T;
    const d = pos(0, j).sub(pos(0, p));
    return d.lengthSq() > 1e-12 ? d.normalize().multiplyScalar(len) : new Vector3(0, len, 0);
  });
  // the second direction of the two-vector frame: the child least parallel to the primary one
  const second = primary.map((ch) => {
    let best = ch[1] ?? -1;
    let score = -1;
    for (const c of ch.slice(1)) {
      const s = rest[c].clone().normalize().cross(rest[ch[0]].clone().normalize()).length();
      if (s > score + 1e-9) [best, score] = [c, s];
    }
    return best;
  });
  const frame = (a: Vector3, b: Vector3): Matrix4 => {
    const e1 = a.clone().normalize();
    const e2 = a.clone().cross(b).normalize();
    const e3 = e1.clone().cross(e2);
    return new Matrix4().makeBasis(e1, e2, e3);
  };
  const globalRot = (t: number): Quaternion[] => {
    const G: Quaternion[] = new Array(J);
    const visit = (j: number): void => {
      const ch = primary[j];
      if (ch.length === 0) G[j] = parents[j] < 0 ? new Quaternion() : G[parents[j]].clone();
      else {
        const v0 = pos(t, ch[0]).sub(pos(t, j));
        if (ch.length === 1 || v0.lengthSq() < 1e-12) {
          G[j] = new Quaternion().setFromUnitVectors(rest[ch[0]].clone().normalize(), v0.normalize());
        } else {
          const c1 = second[j];
          const v1 = pos(t, c1).sub(pos(t, j));
          const Fr = frame(rest[ch[0]], rest[c1]);
          const Fv = frame(v0, v1);
          G[j] = new Quaternion().setFromRotationMatrix(Fv.multiply(Fr.transpose()));
        }
      }
      ch.forEach(visit);
    };
    visit(0);
    return G;
  };
  return { rest, globalRot };
}

export function download(name: string, text: string, type: string): void {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement("a");
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

/** A file name from the prompt: "a person walks" -> "a-person-walks-seed0". */
export function fileStem(text: string, seed: number): string {
  const s = text.toLowerCase().replace(/[^a-z0-9]+/g, "-").replace(/^-+|-+$/g, "").slice(0, 48) || "motion";
  return `${s}-seed${seed}`;
}
