// HumanML3D features -> joint positions (the TypeScript twins of Python's
// attt2m.motion.features.recover_joints / ground_feet / motion_joints; checked against golden.json's
// `recovery` fixture). Feature layout per frame (J joints): [0] root angular velocity about y,
// [1:3] root linear velocity in the root frame (x, z), [3] root height, [4 : 4+3(J-1)]
// root-relative joint positions (in the root's facing frame), then rotations and velocities
// (unused here) and the foot contacts (the manifest's skeleton.grounding.contact_dims, read by groundFeet).

import { groundedMask, lockFeet, rigidJoints, smooth } from "./kinematics";
import type { Grounding, Manifest } from "./manifest";

export type Joints = Float32Array; // (T, J, 3) flattened

/** Rotates v by the inverse of the y-rotation quaternion (cos a, 0, sin a, 0). */
function rotYInv(cos: number, sin: number, x: number, y: number, z: number): [number, number, number] {
  // q^-1 = (w, 0, -s, 0); v' = v + 2 (w (u x v) + u x (u x v)), u = (0, -s, 0)
  const w = cos;
  const s = -sin;
  const uvx = s * z;
  const uvz = -s * x;
  const uuvx = s * uvz;
  const uuvz = -s * uvx;
  return [x + 2 * (w * uvx + uuvx), y, z + 2 * (w * uvz + uuvz)];
}

/** features (T, D) flattened, D >= 4 + 3(J-1) -> joints (T, J, 3) flattened. */
export function recoverJoints(features: ArrayLike<number>, T: number, D: number, J: number): Joints {
  if (features.length !== T * D) {
    throw new Error(`recoverJoints: got ${features.length} values, expected T*D = ${T}*${D}`);
  }
  if (D < 4 + 3 * (J - 1)) throw new Error(`recoverJoints: D = ${D} is too small for ${J} joints`);
  const out = new Float32Array(T * J * 3);
  let angle = 0; // r_rot_ang[t] = sum of rot_vel[0..t-1]
  let px = 0;
  let pz = 0;
  for (let t = 0; t < T; t++) {
    const f = t * D;
    if (t > 0) angle += features[f - D];
    const cos = Math.cos(angle);
    const sin = Math.sin(angle);
    if (t > 0) {
      // root position: cumulative sum of the previous frame's velocity rotated into the world
      const [vx, , vz] = rotYInv(cos, sin, features[f - D + 1], 0, features[f - D + 2]);
      px += vx;
      pz += vz;
    }
    const o = t * J * 3;
    out[o] = px;
    out[o + 1] = features[f + 3];
    out[o + 2] = pz;
    for (let j = 1; j < J; j++) {
      const k = f + 4 + 3 * (j - 1);
      const [x, y, z] = rotYInv(cos, sin, features[k], features[k + 1], features[k + 2]);
      out[o + 3 * j] = x + px;
      out[o + 3 * j + 1] = y;
      out[o + 3 * j + 2] = z + pz;
    }
  }
  return out;
}

/**
 * The twin of Python's attt2m.motion.features.ground_feet: shifts each frame in y so that its lowest
 * grounded foot joint (contact channel > threshold, within `gate` of the clip's floor) stands at
 * y = 0; frames without one get the shift interpolated between their neighbours (held at the
 * ends). No grounded frame at all: the joints are returned unchanged. Returns a new array.
 */
export function groundFeet(joints: ArrayLike<number>, features: ArrayLike<number>, T: number, D: number, J: number, g: Grounding): Joints {
  if (joints.length !== T * J * 3 || features.length !== T * D) {
    throw new Error(`groundFeet: got ${joints.length} joint values and ${features.length} features for T = ${T}`);
  }
  const out = Float32Array.from(joints);
  if (T === 0) return out;
  const F = g.foot_joints.length;
  const down = groundedMask(joints, features, T, D, J, g);
  const frames: number[] = [];
  const heights: number[] = [];
  for (let t = 0; t < T; t++) {
    let m = Infinity;
    for (let i = 0; i < F; i++) if (down[t * F + i]) m = Math.min(m, joints[(t * J + g.foot_joints[i]) * 3 + 1]);
    if (m !== Infinity) {
      frames.push(t);
      heights.push(m);
    }
  }
  if (frames.length === 0) return out;
  let k = 0; // frames[k] <= t < frames[k + 1]
  for (let t = 0; t < T; t++) {
    while (k + 1 < frames.length && frames[k + 1] <= t) k++;
    let shift: number;
    if (t <= frames[0]) shift = heights[0];
    else if (k + 1 >= frames.length) shift = heights[frames.length - 1];
    else {
      const t0 = frames[k];
      const t1 = frames[k + 1];
      const slope = (heights[k + 1] - heights[k]) / (t1 - t0);
      shift = slope * (t - t0) + heights[k]; // numpy.interp's arithmetic, for bit equality
    }
    for (let j = 0; j < J; j++) out[(t * J + j) * 3 + 1] = joints[(t * J + j) * 3 + 1] - shift;
  }
  return out;
}

/** Decoded features -> the joints a motion is shown, downloaded and judged with (Python's
 *  attt2m.motion.features.motion_joints): recovery, smoothing, the rigid skeleton, foot grounding,
 *  then the feet locked where they are down. A skeleton without a rig: recovery and grounding. */
export function motionJoints(features: ArrayLike<number>, T: number, D: number, skel: Manifest["skeleton"]): Joints {
  const J = skel.n_joints;
  const raw = recoverJoints(features, T, D, J);
  const rig = skel.rig;
  if (!rig || T === 0) return groundFeet(raw, features, T, D, J, skel.grounding);
  const body = rigidJoints(smooth(raw, T, rig.smoothing), T, skel.parents, rig);
  return lockFeet(groundFeet(body, features, T, D, J, skel.grounding), features, T, D, J, rig, skel.grounding);
}
