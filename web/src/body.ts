// The mannequin: shaded capsules and ellipsoids made in code, rigidly parented to the skeleton's
// joint frames, and their posing. Geometries and materials are shared by every segment and every
// Body (four players side by side draw the same few buffers).
//
// With a rig (rest offsets) and the joints' global rotations (kinematics.ts jointRotations), a
// segment hangs off one joint: world = T(p[anchor]) · R[frame] · local, where `local` is fixed at
// build from the rest offsets (the rest pose faces +z, left is +x, up is +y). The t2m joint names
// give the pelvis, torso, chest, neck, head (a face on its +z side), hands and feet their shapes;
// any other bone is a capsule along its rest offset. Without a rig or rotations (a KIT skeleton,
// a solver that failed) each bone is an ellipsoid stretched between its two joints instead.
import * as THREE from "three";

export type Side = "left" | "right" | "centre";

export interface BodySkeleton {
  parents: number[];
  joint_names: string[];
  kinematic_chain?: number[][];
  rig?: { rest_offsets: number[][] } | null;
}

export const SIDE_COLOURS: Record<Side, number> = { left: 0x4f8fdc, right: 0xe0844a, centre: 0xb4b9c4 };
const FACE_COLOUR = 0x20242c;
const GHOST_OPACITY = 0.35; // the body over the skeleton ("both")

/** What a segment is: joint-frame rigid (rest offsets and rotations) or a bone between two joints. */
export interface Segment {
  name: string; // "left_upper_arm", "head", "nose", "bone:left_elbow" ...
  side: Side | "face";
  mesh: THREE.Mesh;
  /** rigid: placed at p[anchor], turned by R[frame], then by `local` */
  anchor: number;
  frame: number;
  local: THREE.Matrix4;
  /** the bone (parent -> child) it spans, for the fallback set and the tests; -1 for none */
  bone: number;
}

// ---------- shared geometries and materials ----------
let sphere: THREE.SphereGeometry | null = null;
const capsules = new Map<string, THREE.CapsuleGeometry>();
let solid: Record<Side | "face", THREE.MeshStandardMaterial> | null = null;
let ghost: Record<Side | "face", THREE.MeshStandardMaterial> | null = null;

function unitSphere(): THREE.SphereGeometry {
  return (sphere ??= new THREE.SphereGeometry(1, 18, 12));
}

/** A capsule along +y centred on the origin: the cylinder part `length` long (joint to joint),
 * the caps of `radius` past each end. Shared by key (the same bone of every player, and the
 * two sides). */
function capsule(radius: number, length: number): THREE.CapsuleGeometry {
  const key = `${radius}:${length}`; // exact: a rounded key would hand a bone another's length
  let g = capsules.get(key);
  if (!g) capsules.set(key, (g = new THREE.CapsuleGeometry(radius, length, 4, 12, 1)));
  return g;
}

function materials(translucent: boolean): Record<Side | "face", THREE.MeshStandardMaterial> {
  const make = (color: number, roughness: number) =>
    new THREE.MeshStandardMaterial(translucent ? { color, roughness, transparent: true, opacity: GHOST_OPACITY, depthWrite: false } : { color, roughness });
  const build = () => ({ left: make(SIDE_COLOURS.left, 0.6), right: make(SIDE_COLOURS.right, 0.6), centre: make(SIDE_COLOURS.centre, 0.65), face: make(FACE_COLOUR, 0.4) });
  return translucent ? (ghost ??= build()) : (solid ??= build());
}

// ---------- helpers ----------
const v3 = (a: number[] | undefined): THREE.Vector3 => (a ? new THREE.Vector3(a[0], a[1], a[2]) : new THREE.Vector3());

/** The side of a joint from its name: t2m's left_ / right_, MMM's L / R prefixes (LS, RMrot). */
export function sideOf(name: string): Side {
  if (/^left[_\s-]|^l_/i.test(name) || /^L[A-Z]/.test(name)) return "left";
  if (/^right[_\s-]|^r_/i.test(name) || /^R[A-Z]/.test(name)) return "right";
  return "centre";
}

/** A segment's fixed transform in its joint's frame: long axis `axis` (through `centre`), its
 * first cross axis as close to `hint` as it can be, then scaled by (sx, sy, sz) on those axes. */
function localMatrix(centre: THREE.Vector3, axis: THREE.Vector3, hint: THREE.Vector3, scale: THREE.Vector3): THREE.Matrix4 {
  const y = axis.clone().normalize();
  let x = hint.clone().sub(y.clone().multiplyScalar(hint.dot(y)));
  if (x.lengthSq() < 1e-8) x = Math.abs(y.x) < 0.9 ? new THREE.Vector3(1, 0, 0).sub(y.clone().multiplyScalar(y.x)) : new THREE.Vector3(0, 0, 1).sub(y.clone().multiplyScalar(y.z));
  x.normalize();
  const z = new THREE.Vector3().crossVectors(x, y);
  const m = new THREE.Matrix4().makeBasis(x, y, z);
  m.scale(scale);
  m.setPosition(centre);
  return m;
}

const X = new THREE.Vector3(1, 0, 0);
const Z = new THREE.Vector3(0, 0, 1);
const ONE = new THREE.Vector3(1, 1, 1);

// capsule radii (m) of the t2m bones, by the child joint's name without its side
const LIMB_RADIUS: Record<string, number> = { shoulder: 0.05, elbow: 0.046, wrist: 0.038, knee: 0.07, ankle: 0.052, head: 0.048 };
// bones drawn by another shape (inside the pelvis or the chest, or the foot)
const COVERED = new Set(["left_hip", "right_hip", "neck", "left_collar", "right_collar", "left_foot", "right_foot"]);

export class Body {
  readonly root = new THREE.Group();
  /** true: the segments follow the joints' rotations (a rig was given); false: bones only */
  readonly rigid: boolean;
  readonly segments: Segment[] = [];
  /** one ellipsoid per bone between its joints: the fallback without rotations */
  readonly bones: Segment[] = [];
  private readonly J: number;
  private readonly rigidGroup = new THREE.Group();
  private readonly boneGroup = new THREE.Group();
  private ghostly = false;

  constructor(private readonly skel: BodySkeleton) {
    this.J = skel.parents.length;
    const offsets = skel.rig?.rest_offsets;
    this.rigid = !!offsets && offsets.length === this.J && offsets.every((o) => o.length === 3 && o.every(Number.isFinite));
    if (this.rigid) this.buildRigid(offsets!);
    this.buildBones();
    this.root.add(this.rigidGroup, this.boneGroup);
    this.boneGroup.visible = !this.rigid;
  }

  private add(list: Segment[], group: THREE.Group, s: Omit<Segment, "mesh">, geometry: THREE.BufferGeometry): void {
    const mesh = new THREE.Mesh(geometry, materials(this.ghostly)[s.side]);
    mesh.name = s.name;
    mesh.matrixAutoUpdate = false;
    mesh.castShadow = s.side !== "face";
    mesh.matrix.copy(s.local);
    group.add(mesh);
    list.push({ ...s, mesh });
  }

  private buildRigid(off: number[][]): void {
    const names = this.skel.joint_names;
    const at = (n: string) => names.indexOf(n);
    const rigid = (name: string, side: Side | "face", anchor: number, local: THREE.Matrix4, geometry: THREE.BufferGeometry, bone = -1) =>
      this.add(this.segments, this.rigidGroup, { name, side, anchor, frame: anchor, local, bone }, geometry);
    const ell = (name: string, side: Side | "face", anchor: number, centre: THREE.Vector3, axis: THREE.Vector3, hint: THREE.Vector3, sx: number, sy: number, sz: number, bone = -1) =>
      rigid(name, side, anchor, localMatrix(centre, axis, hint, new THREE.Vector3(sx, sy, sz)), unitSphere(), bone);
    const spine = ["spine1", "spine2", "spine3"].map(at);
    const torso = at("pelvis") >= 0 && spine.every((j) => j >= 0);

    // every bone: a capsule along its rest offset, from the parent joint to the child (t2m's torso
    // bones are ellipsoids, and the bones inside the pelvis, the chest or the feet are left out)
    for (let c = 0; c < this.J; c++) {
      const p = this.skel.parents[c];
      const o = v3(off[c]);
      const len = o.length();
      if (p < 0 || len < 1e-4 || COVERED.has(names[c])) continue;
      const side = sideOf(names[c]);
      if (torso && spine.includes(c)) {
        // the abdomen: wide capsules, flattened front to back, one column from the pelvis up
        const r = c === spine[0] ? 0.105 : c === spine[1] ? 0.11 : 0.115;
        rigid(`torso_${names[c]}`, "centre", p, localMatrix(o.clone().multiplyScalar(0.5), o, X, new THREE.Vector3(1, 1, 0.75)), capsule(r, len), c);
        continue;
      }
      const r = LIMB_RADIUS[names[c].replace(/^(left|right)_/, "")] ?? Math.min(0.06, Math.max(0.03, 0.16 * len));
      rigid(`bone:${names[c]}`, side, p, localMatrix(o.clone().multiplyScalar(0.5), o, X, ONE), capsule(r, len), c);
    }

    const pelvis = at("pelvis");
    const [lh, rh] = [at("left_hip"), at("right_hip")];
    if (pelvis >= 0 && lh >= 0 && rh >= 0) {
      const [a, b] = [v3(off[lh]), v3(off[rh])];
      const half = a.distanceTo(b) / 2;
      const mid = a.clone().add(b).multiplyScalar(0.5).multiply(new THREE.Vector3(1, 0.6, 0.3)); // from the root towards the hips
      ell("pelvis", "centre", pelvis, mid.add(new THREE.Vector3(0, 0.02, 0)), new THREE.Vector3(0, 1, 0), X, half + 0.06, 0.1, 0.09);
    }
    const [s3, neck] = [at("spine3"), at("neck")];
    if (s3 >= 0 && neck >= 0) {
      const n = v3(off[neck]);
      const half = ["left", "right"].map((sd) => {
        const [c, sh] = [at(`${sd}_collar`), at(`${sd}_shoulder`)];
        return (c >= 0 ? Math.abs(off[c][0]) : 0) + (sh >= 0 ? Math.abs(off[sh][0]) : 0);
      });
      const wide = Math.max(0.15, 0.8 * Math.max(...half)); // the chest's half width: 0.8 of the shoulders'
      ell("chest", "centre", s3, n.clone().multiplyScalar(0.42), n, X, wide, 0.56 * n.length(), 0.105);
    }
    const head = at("head");
    if (head >= 0) {
      // the head's frame is the neck's; the face is on its +z side
      const up = new THREE.Vector3(0, 1, 0);
      ell("head", "centre", head, new THREE.Vector3(0, 0.085, 0.01), up, X, 0.088, 0.112, 0.1);
      ell("nose", "centre", head, new THREE.Vector3(0, 0.07, 0.108), Z, X, 0.014, 0.024, 0.016);
      for (const sx of [1, -1]) ell(sx > 0 ? "left_eye" : "right_eye", "face", head, new THREE.Vector3(0.034 * sx, 0.1, 0.088), Z, X, 0.016, 0.012, 0.016);
    }
    for (const s of ["left", "right"] as const) {
      const wrist = at(`${s}_wrist`);
      if (wrist >= 0 && off[wrist]) {
        // posed by the wrist's frame (the elbow's), along the forearm's rest direction; flat across x
        const d = v3(off[wrist]).normalize();
        ell(`${s}_hand`, s, wrist, d.clone().multiplyScalar(0.075), d, X, 0.024, 0.08, 0.048);
      }
      const [ankle, foot] = [at(`${s}_ankle`), at(`${s}_foot`)];
      if (ankle >= 0 && foot >= 0 && this.skel.parents[foot] === ankle) {
        // from behind the ankle (the heel) to past the toe joint, flat, wide across x
        const f = v3(off[foot]);
        const len = f.length();
        if (len > 1e-4) ell(`${s}_foot`, s, ankle, f.clone().multiplyScalar(0.42).add(new THREE.Vector3(0, -0.012, 0)), f, X, 0.048, 0.72 * len, 0.032, foot);
      }
    }
  }

  private buildBones(): void {
    // the fallback: one ellipsoid per bone, between the joints (pose() sets its matrix each frame)
    const chainOf = new Array<number>(this.J).fill(2);
    this.skel.kinematic_chain?.forEach((chain, k) => chain.slice(1).forEach((j) => (chainOf[j] = k)));
    for (let c = 0; c < this.J; c++) {
      if (this.skel.parents[c] < 0) continue;
      let side = sideOf(this.skel.joint_names[c] ?? "");
      if (side === "centre" && chainOf[c] !== 2 && !this.skel.joint_names.some((n) => sideOf(n) !== "centre")) side = chainOf[c] % 2 === 0 ? "right" : "left"; // chain order: right leg, left leg, spine, right arm, left arm
      this.add(this.bones, this.boneGroup, { name: `bone:${this.skel.joint_names[c] ?? c}`, side, anchor: this.skel.parents[c], frame: -1, local: new THREE.Matrix4(), bone: c }, unitSphere());
    }
  }

  /** Translucent (over the skeleton) or solid. */
  set translucent(on: boolean) {
    if (on === this.ghostly) return;
    this.ghostly = on;
    const mats = materials(on);
    for (const s of [...this.segments, ...this.bones]) s.mesh.material = mats[s.side];
  }

  get translucent(): boolean {
    return this.ghostly;
  }

  private readonly m = new THREE.Matrix4();
  private readonly a = new THREE.Vector3();
  private readonly b = new THREE.Vector3();
  private readonly q = new THREE.Quaternion();
  private static readonly UP = new THREE.Vector3(0, 1, 0);

  /** Poses frame f of joints (T, J, 3) flattened; rotations (T, J, 9) row-major from
   * jointRotations, or null (then the bones-only fallback is shown). */
  pose(joints: Float32Array | Float64Array, f: number, rotations: Float64Array | null): void {
    const J = this.J;
    const o = f * J * 3;
    const useRigid = this.rigid && !!rotations && rotations.length >= (f + 1) * J * 9;
    this.rigidGroup.visible = useRigid;
    this.boneGroup.visible = !useRigid;
    if (useRigid) {
      const r = rotations!;
      for (const s of this.segments) {
        const k = (f * J + s.frame) * 9;
        const pj = o + 3 * s.anchor;
        this.m.set(r[k], r[k + 1], r[k + 2], joints[pj], r[k + 3], r[k + 4], r[k + 5], joints[pj + 1], r[k + 6], r[k + 7], r[k + 8], joints[pj + 2], 0, 0, 0, 1);
        s.mesh.matrix.multiplyMatrices(this.m, s.local);
        s.mesh.matrixWorldNeedsUpdate = true;
      }
      return;
    }
    for (const s of this.bones) {
      const p = o + 3 * s.anchor;
      const c = o + 3 * s.bone;
      this.a.set(joints[p], joints[p + 1], joints[p + 2]);
      this.b.set(joints[c] - joints[p], joints[c + 1] - joints[p + 1], joints[c + 2] - joints[p + 2]);
      const len = this.b.length();
      const r = Math.min(0.06, Math.max(0.028, 0.15 * len));
      if (len > 1e-6) this.q.setFromUnitVectors(Body.UP, this.b.divideScalar(len));
      else this.q.identity();
      this.a.addScaledVector(this.b, len / 2); // the midpoint
      s.mesh.matrix.compose(this.a, this.q, this.b.set(r, Math.max(len / 2 + 0.3 * r, 1e-4), r));
      s.mesh.matrixWorldNeedsUpdate = true;
    }
  }
}
