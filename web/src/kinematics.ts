// The rigid skeleton (the TypeScript twin of Python's attt2m.motion.rigid, bit for bit): joint
// rotations solved from positions, forward kinematics with the rig's bone lengths, temporal
// smoothing and foot locking with a two-bone leg IK. Every operation is float64 arithmetic in the
// same order as the Python; checked against golden.json's `recovery.motion`.
//
// Frames: joint j has a global rotation G[j] (3x3, row-major, acting on column vectors); a child c
// sits at p[c] = p[j] + G[j] · rest_offsets[c]. A joint with several children takes the frame of
// two vectors (rig.frames: [j, a_from, a_to, b_from, b_to]); one with a single child takes its
// parent's rotation turned by the swing that points its bone; a leaf keeps its parent's frame.

import type { Grounding } from "./manifest";

export interface Rig {
  rest_offsets: number[][]; // (J, 3) m: joint j's offset from its parent, in the parent's frame
  frames: number[][]; // [joint, a_from, a_to, b_from, b_to] for each joint with several children
  legs: number[][]; // [hip, knee, ankle, toe]: the joints the foot lock moves
  blend_frames: number; // a lock fades over this many frames in x and z
  blend_height_frames: number; // ... and in y
  hold_height: number; // m: a lock lasts while its joint stays this close to the lock's height
  hold_radius: number; // m: ... and this close to it on the floor
  smoothing: number[]; // temporal kernel on the raw joints (odd length)
}


const TINY = 1e-12;
type V3 = [number, number, number];
type M3 = number[]; // 9, row-major

const dot = (a: V3, b: V3): number => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a: V3, b: V3): V3 => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a: V3): number => Math.sqrt(dot(a, a));
const sub = (a: V3, b: V3): V3 => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];

function unit(a: V3, fallback: () => V3): V3 {
  const n = norm(a);
  return n > TINY ? [a[0] / n, a[1] / n, a[2] / n] : fallback();
}

function perpendicular(u: V3): V3 {
  const p = cross(u, Math.abs(u[0]) > 0.9 ? [0, 1, 0] : [1, 0, 0]);
  const n = norm(p);
  return [p[0] / n, p[1] / n, p[2] / n];
}

function matvec(R: ArrayLike<number>, o: number, v: ArrayLike<number>): V3 {
  return [
    R[o] * v[0] + R[o + 1] * v[1] + R[o + 2] * v[2],
    R[o + 3] * v[0] + R[o + 4] * v[1] + R[o + 5] * v[2],
    R[o + 6] * v[0] + R[o + 7] * v[1] + R[o + 8] * v[2],
  ];
}

/** A (at ao) · B (at bo) -> out (at oo); all 3x3 row-major. */
function matmul(A: ArrayLike<number>, ao: number, B: ArrayLike<number>, bo: number, out: Float64Array | number[], oo: number): void {
  const r = new Array<number>(9);
  for (let i = 0; i < 3; i++)
    for (let k = 0; k < 3; k++) r[3 * i + k] = A[ao + 3 * i] * B[bo + k] + A[ao + 3 * i + 1] * B[bo + 3 + k] + A[ao + 3 * i + 2] * B[bo + 6 + k];
  for (let i = 0; i < 9; i++) out[oo + i] = r[i];
}

/** Columns e1 = a/|a|, e2 = the unit part of b orthogonal to e1, e3 = e1 x e2. */
function frame(a: V3, b: V3): M3 {
  const e1 = unit(a, () => [1, 0, 0]);
  const d = dot(b, e1);
  const e2 = unit([b[0] - d * e1[0], b[1] - d * e1[1], b[2] - d * e1[2]], () => perpendicular(e1));
  const e3 = cross(e1, e2);
  return [e1[0], e2[0], e3[0], e1[1], e2[1], e3[1], e1[2], e2[2], e3[2]];
}

/** The smallest rotation turning unit u into unit v (I + [w]x + [w]x^2 / (1 + c)). */
function swing(u: V3, v: V3): M3 {
  const w = cross(u, v);
  const c = dot(u, v);
  const eye = [1, 0, 0, 0, 1, 0, 0, 0, 1];
  if (1.0 + c < 1e-9) {
    const n = perpendicular(u);
    const out: M3 = new Array(9);
    for (let i = 0; i < 3; i++) for (let k = 0; k < 3; k++) out[3 * i + k] = 2.0 * n[i] * n[k] - eye[3 * i + k];
    return out;
  }
  const k = 1.0 / (1.0 + c);
  const K = [0, -w[2], w[1], w[2], 0, -w[0], -w[1], w[0], 0];
  const K2: number[] = new Array(9);
  matmul(K, 0, K, 0, K2, 0);
  return eye.map((e, i) => e + K[i] + K2[i] * k);
}

/** Joints with every parent before its children (by depth, then index). */
function order(parents: number[]): number[] {
  const depth = parents.map((_, j) => {
    let d = 0;
    for (let k = j; parents[k] >= 0; k = parents[k]) d++;
    return d;
  });
  return parents.map((_, j) => j).sort((a, b) => depth[a] - depth[b] || a - b);
}

/** joints (T, J, 3) flattened -> global rotation of every joint's frame (T, J, 9): 3x3 row-major.
 *  Child c's position = p[parent(c)] + R[parent(c)] · rest_offsets[c]. A leaf's frame is its parent's. */
export function jointRotations(joints: ArrayLike<number>, T: number, parents: number[], rig: Rig): Float64Array {
  const J = parents.length;
  const G = new Float64Array(T * J * 9);
  const children = parents.map((_, j) => parents.flatMap((p, c) => (p === j ? [c] : [])));
  const rest = rig.rest_offsets as V3[];
  const restPos = (j: number, x: number): V3 => (x === j ? [0, 0, 0] : rest[x]);
  const frames = new Map(rig.frames.map((f) => [f[0], f.slice(1)]));
  const restFrames = new Map<number, M3>();
  for (const [j, [af, at, bf, bt]] of frames) {
    const F = frame(sub(restPos(j, at), restPos(j, af)), sub(restPos(j, bt), restPos(j, bf)));
    restFrames.set(j, [F[0], F[3], F[6], F[1], F[4], F[7], F[2], F[5], F[8]]); // transposed
  }
  const eye = [1, 0, 0, 0, 1, 0, 0, 0, 1];
  const ord = order(parents);
  const P = (t: number, j: number): V3 => [joints[(t * J + j) * 3], joints[(t * J + j) * 3 + 1], joints[(t * J + j) * 3 + 2]];
  for (let t = 0; t < T; t++) {
    for (const j of ord) {
      const o = (t * J + j) * 9;
      const p = parents[j];
      const ref: ArrayLike<number> = p >= 0 ? G : eye;
      const ro = p >= 0 ? (t * J + p) * 9 : 0;
      const f = frames.get(j);
      if (f) {
        const [af, at, bf, bt] = f;
        const obs = frame(sub(P(t, at), P(t, af)), sub(P(t, bt), P(t, bf)));
        matmul(obs, 0, restFrames.get(j) as M3, 0, G, o);
      } else if (children[j].length === 1) {
        const c = children[j][0];
        const u = unit(matvec(ref, ro, rest[c]), () => [0, 1, 0]);
        const v = unit(sub(P(t, c), P(t, j)), () => u);
        matmul(swing(u, v), 0, ref, ro, G, o);
      } else if (children[j].length === 0) {
        for (let i = 0; i < 9; i++) G[o + i] = ref[ro + i];
      } else throw new Error(`rig: joint ${j} has ${children[j].length} children and no frame in rig.frames`);
    }
  }
  return G;
}

/** Global rotations (T, J, 9) and root positions (joint 0 of `rootFrom`) -> joints (T, J, 3). */
export function forwardKinematics(G: Float64Array, rootFrom: ArrayLike<number>, T: number, parents: number[], rig: Rig): Float64Array {
  const J = parents.length;
  const P = new Float64Array(T * J * 3);
  const ord = order(parents).slice(1);
  for (let t = 0; t < T; t++) {
    const o = t * J * 3;
    for (let i = 0; i < 3; i++) P[o + i] = rootFrom[o + i];
    for (const c of ord) {
      const p = parents[c];
      const d = matvec(G, (t * J + p) * 9, rig.rest_offsets[c]);
      for (let i = 0; i < 3; i++) P[o + 3 * c + i] = P[o + 3 * p + i] + d[i];
    }
  }
  return P;
}

/** (T, N) flattened -> sum_k kernel[k] x[t + k - r], frames clamped to the clip (float64). */
export function smooth(x: ArrayLike<number>, T: number, kernel: number[]): Float64Array {
  const N = T ? x.length / T : 0;
  if (kernel.length === 1 && kernel[0] === 1.0) return Float64Array.from(x);
  const r = Math.floor(kernel.length / 2);
  const out = new Float64Array(x.length);
  for (let k = 0; k < kernel.length; k++) {
    const w = kernel[k];
    for (let t = 0; t < T; t++) {
      const s = Math.min(Math.max(t + k - r, 0), T - 1) * N;
      for (let i = 0; i < N; i++) out[t * N + i] = out[t * N + i] + w * x[s + i];
    }
  }
  return out;
}

/** joints (T, J, 3) -> the same bone directions with the rig's lengths, from the root (float64). */
export function rigidJoints(joints: ArrayLike<number>, T: number, parents: number[], rig: Rig): Float64Array {
  return forwardKinematics(jointRotations(joints, T, parents, rig), joints, T, parents, rig);
}

/** numpy.quantile's default (linear) of an unsorted array, 0 <= q <= 1. */
function quantile(values: ArrayLike<number>, q: number): number {
  const a = Float64Array.from(values).sort();
  const pos = q * (a.length - 1);
  const lo = Math.floor(pos);
  const hi = Math.min(lo + 1, a.length - 1);
  const t = pos - lo;
  // numpy's _lerp: a + (b - a) t, from the upper end when t >= 0.5
  return t >= 0.5 ? a[hi] - (a[hi] - a[lo]) * (1 - t) : a[lo] + (a[hi] - a[lo]) * t;
}

/** (T, F) flattened: 1 where foot joint i is down in frame t (its contact channel above the
 *  threshold and it within `gate` of the clip's floor: the `floor_quantile` quantile of the lowest
 *  foot joint's height per frame). Python's attt2m.motion.features.grounded_mask. */
export function groundedMask(joints: ArrayLike<number>, features: ArrayLike<number>, T: number, D: number, J: number, c: Grounding): Uint8Array {
  const F = c.foot_joints.length;
  const lowest = new Float64Array(T);
  for (let t = 0; t < T; t++) {
    let m = Infinity;
    for (let i = 0; i < F; i++) m = Math.min(m, joints[(t * J + c.foot_joints[i]) * 3 + 1]);
    lowest[t] = m;
  }
  const ceiling = quantile(lowest, c.floor_quantile) + c.gate;
  const out = new Uint8Array(T * F);
  for (let t = 0; t < T; t++) {
    for (let i = 0; i < F; i++) {
      out[t * F + i] = features[t * D + c.contact_dims[i]] > c.contact_threshold && joints[(t * J + c.foot_joints[i]) * 3 + 1] <= ceiling ? 1 : 0;
    }
  }
  return out;
}

const smoothstepWeight = (d: number, blend: number): number => {
  const x = 1.0 - d / (blend + 1.0);
  return d <= blend ? x * x * (3.0 - 2.0 * x) : 0.0;
};

/** One joint's positions (T, 3) and contact mask -> lock position (T, 3) and weight (T, 3)
 *  (Python's rigid.lock_targets). */
function lockTargets(P: Float64Array, down: boolean[], rig: Rig): { target: Float64Array; weight: Float64Array } {
  const T = down.length;
  const target = Float64Array.from(P);
  const weight = new Float64Array(T * 3);
  const r2 = rig.hold_radius * rig.hold_radius;
  for (let s0 = 0; s0 < T; s0++) {
    if (!down[s0] || (s0 > 0 && down[s0 - 1])) continue;
    let e = s0;
    while (e < T && down[e]) e++;
    const mean: V3 = [P[3 * s0], P[3 * s0 + 1], P[3 * s0 + 2]];
    for (let k = s0 + 1; k < e; k++) for (let i = 0; i < 3; i++) mean[i] = mean[i] + P[3 * k + i];
    for (let i = 0; i < 3; i++) mean[i] = mean[i] / (e - s0);
    const hold = mean[1] + rig.hold_height;
    const near = (k: number): boolean => {
      const dx = P[3 * k] - mean[0];
      const dz = P[3 * k + 2] - mean[2];
      return P[3 * k + 1] < hold && dx * dx + dz * dz < r2;
    };
    let sx = s0;
    let ex = e;
    while (sx > 0 && !down[sx - 1] && near(sx - 1)) sx--;
    while (ex < T && !down[ex] && near(ex)) ex++;
    for (let t = 0; t < T; t++) {
      const d = Math.max(Math.max(s0 - t, t - (e - 1)), 0); // frames outside the run
      const dxz = Math.max(Math.max(sx - t, t - (ex - 1)), 0); // ... outside the grown run
      const wxz = smoothstepWeight(dxz, rig.blend_frames);
      const wy = smoothstepWeight(d, rig.blend_height_frames);
      if (wxz + wy > weight[3 * t] + weight[3 * t + 1]) {
        for (let i = 0; i < 3; i++) target[3 * t + i] = mean[i];
        weight[3 * t] = wxz;
        weight[3 * t + 1] = wy;
        weight[3 * t + 2] = wxz;
      }
    }
  }
  return { target, weight };
}

/** Rigid, grounded joints (T, J, 3) and their features (T, D) -> joints whose ankles and toes hold
 *  still while down, the legs reaching them by IK (Python's rigid.lock_feet). */
export function lockFeet(joints: ArrayLike<number>, features: ArrayLike<number>, T: number, D: number, J: number, rig: Rig, c: Grounding): Float32Array {
  const P = Float64Array.from(joints);
  if (rig.legs.length === 0 || T === 0) return Float32Array.from(P);
  const F = c.foot_joints.length;
  const mask = groundedMask(P, features, T, D, J, c);
  const downOf = (joint: number): boolean[] => {
    const i = c.foot_joints.indexOf(joint);
    return Array.from({ length: T }, (_, t) => mask[t * F + i] === 1);
  };
  const track = (j: number): Float64Array => {
    const out = new Float64Array(T * 3);
    for (let t = 0; t < T; t++) for (let i = 0; i < 3; i++) out[3 * t + i] = P[(t * J + j) * 3 + i];
    return out;
  };
  const length = (j: number): number => norm(rig.rest_offsets[j] as V3);
  for (const [hip, knee, ankle, toe] of rig.legs) {
    const a = lockTargets(track(ankle), downOf(ankle), rig);
    const f = lockTargets(track(toe), downOf(toe), rig);
    const [l1, l2, l3] = [length(knee), length(ankle), length(toe)];
    for (let t = 0; t < T; t++) {
      const aw = a.weight.subarray(3 * t, 3 * t + 3);
      const tw = f.weight.subarray(3 * t, 3 * t + 3);
      if (!(aw[0] > 0 || aw[1] > 0 || tw[0] > 0 || tw[1] > 0)) continue;
      const at = (j: number): V3 => [P[(t * J + j) * 3], P[(t * J + j) * 3 + 1], P[(t * J + j) * 3 + 2]];
      const H = at(hip);
      const K0 = at(knee);
      const A0 = at(ankle);
      const F0 = at(toe);
      const aT = a.target.subarray(3 * t, 3 * t + 3);
      const tT = f.target.subarray(3 * t, 3 * t + 3);
      let target: V3 = [0, 1, 2].map((i) => A0[i] + aw[i] * (aT[i] - A0[i])) as V3;
      const dir = unit(sub(target, tT as unknown as V3), () => unit(sub(A0, F0), () => [0, 0, -1]));
      const onToe: V3 = [0, 1, 2].map((i) => tT[i] + l3 * dir[i]) as V3;
      target = [0, 1, 2].map((i) => target[i] + tw[i] * (onToe[i] - target[i])) as V3;
      // two-bone IK: the hip stays, the knee in the plane of hip, target and old knee
      const dv = sub(target, H);
      const d = norm(dv);
      const u = unit(dv, () => unit(sub(A0, H), () => [0, -1, 0]));
      const dc = Math.min(Math.max(d, Math.abs(l1 - l2) + 1e-6), (l1 + l2) * (1.0 - 1e-6));
      const ka = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc);
      const kh = Math.sqrt(Math.max(l1 * l1 - ka * ka, 0.0));
      const q = sub(K0, H);
      const qu = dot(q, u);
      const pole = unit([q[0] - qu * u[0], q[1] - qu * u[1], q[2] - qu * u[2]], () => perpendicular(u));
      const K: V3 = [0, 1, 2].map((i) => H[i] + ka * u[i] + kh * pole[i]) as V3;
      const A: V3 = [0, 1, 2].map((i) => H[i] + dc * u[i]) as V3;
      const free: V3 = [0, 1, 2].map((i) => F0[i] + (A[i] - A0[i])) as V3;
      const toeTo: V3 = [0, 1, 2].map((i) => free[i] + tw[i] * (tT[i] - free[i])) as V3;
      const fd = unit(sub(toeTo, A), () => unit(sub(F0, A0), () => [0, 0, 1]));
      let toePos: V3 = [0, 1, 2].map((i) => A[i] + l3 * fd[i]) as V3;
      const lo = Math.min(F0[1], 0.0);
      if (toePos[1] < lo) {
        // not below the floor unless it was: the same heading, the horizontal reach shortened
        const dy = lo - A[1];
        const reach = Math.sqrt(Math.max(l3 * l3 - dy * dy, 0.0));
        const hx = toePos[0] - A[0];
        const hz = toePos[2] - A[2];
        const n = Math.sqrt(hx * hx + hz * hz);
        const ok = n > TINY;
        toePos = [A[0] + reach * (ok ? hx / n : 0.0), lo, A[2] + reach * (ok ? hz / n : 1.0)];
      }
      for (let i = 0; i < 3; i++) {
        P[(t * J + knee) * 3 + i] = K[i];
        P[(t * J + ankle) * 3 + i] = A[i];
        P[(t * J + toe) * 3 + i] = toePos[i];
      }
    }
  }
  return Float32Array.from(P);
}
