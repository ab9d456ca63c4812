// HumanML3D features -> joint positions (the TypeScript twin of Python's
// attt2m.features.recover_joints; checked against golden.json's `recovery` fixture).
// Feature layout per frame (J joints): [0] root angular velocity about y, [1:3] root linear
// velocity in the root frame (x, z), [3] root height, [4 : 4+3(J-1)] root-relative joint positions
// (in the root's facing frame), then rotations, velocities and foot contacts (unused here).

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
