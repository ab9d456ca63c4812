// The stage's camera with Follow off: a view of the whole motion (every joint of every frame, and
// the floor under it), seen from the camera's current direction.

export type Vec3 = [number, number, number];

export interface Framing {
  target: Vec3; // the orbit camera's target: the centre of the motion's box
  position: Vec3; // the camera: along `direction` from the target, far enough to see the whole box
}

/**
 * joints (T, J, 3), y up; direction: camera minus target (any length); fovDeg: the vertical field of
 * view; aspect: width / height. The camera looks at the centre of the box that holds every joint of
 * every frame (and the floor), from the nearest distance at which all eight corners of that box,
 * enlarged by `margin`, lie inside both the vertical and the horizontal field of view.
 */
export function frameMotion(joints: Float32Array, frames: number, J: number, direction: Vec3, fovDeg: number, aspect: number, margin = 1.1): Framing {
  const n = Math.hypot(...direction) || 1;
  const back = direction.map((v) => v / n) as Vec3; // from the target towards the camera
  if (!(frames * J > 0)) return { target: [0, 0.9, 0], position: [3 * back[0], 0.9 + 3 * back[1], 3 * back[2]] };
  const lo: Vec3 = [Infinity, 0, Infinity]; // the floor (y = 0) is always in view
  const hi: Vec3 = [-Infinity, 0, -Infinity];
  for (let i = 0; i < frames * J; i++) {
    for (let a = 0; a < 3; a++) {
      const v = joints[3 * i + a];
      if (v < lo[a]) lo[a] = v;
      if (v > hi[a]) hi[a] = v;
    }
  }
  const target = lo.map((l, a) => (l + hi[a]) / 2) as Vec3;
  // the camera's axes: forward (towards the target), right, up (y up)
  const fwd = back.map((v) => -v) as Vec3;
  const right = normalise(cross(fwd, [0, 1, 0]));
  const up = cross(right, fwd);
  const tanV = Math.tan((fovDeg * Math.PI) / 360);
  const tanH = tanV * aspect;
  let distance = 1;
  for (let k = 0; k < 8; k++) {
    const p = [k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]].map((v, a) => v - target[a]) as Vec3;
    const depth = dot(p, fwd); // the corner's depth beyond the target
    distance = Math.max(distance, (margin * Math.abs(dot(p, right))) / tanH - depth, (margin * Math.abs(dot(p, up))) / tanV - depth);
  }
  const position = target.map((c, a) => c + back[a] * distance) as Vec3;
  return { target, position };
}

function dot(a: Vec3, b: Vec3): number {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

function cross(a: Vec3, b: Vec3): Vec3 {
  return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
}

function normalise(a: Vec3): Vec3 {
  const n = Math.hypot(...a) || 1;
  return [a[0] / n, a[1] / n, a[2] / n];
}
