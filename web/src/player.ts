// three.js renderer for one motion: the mannequin (body.ts) and/or the stick skeleton (bones and
// joints), ground grid (1 m squares) with shadow, the root trajectory on the ground, and an orbit
// camera that follows the root or, with Follow off, frames the whole motion.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { frameMotion } from "./stage";
import { Body, SIDE_COLOURS } from "./body";
import { jointRotations, type Rig } from "./kinematics";
import type { Show } from "./share";

export interface SkeletonSpec {
  parents: number[];
  kinematic_chain: number[][];
  joint_names: string[];
  rig?: Rig | null; // absent or null (a KIT skeleton): the body is drawn bone by bone
}

export interface PlayerMotion {
  joints: Float32Array; // (T, J, 3)
  frames: number;
}

const FOLLOW_TAU = 0.13; // s: the follow camera's time constant (0.12 of the gap per frame at 60 fps)
const CHAIN_COLOURS = [0xe07a3f, 0x3f8fe0, 0xb8bcc6, 0xf0a35e, 0x6cb0f0]; // right leg, left leg, spine, right arm, left arm

let webgl: boolean | null = null;

/** Whether this page can get a WebGL context (WebGL may be off, blocked, or have no driver): asked
 * once, on a scratch canvas whose context is given back at once. A Player needs it. */
export function webglAvailable(): boolean {
  if (webgl === null) {
    try {
      const gl = document.createElement("canvas").getContext("webgl2");
      gl?.getExtension("WEBGL_lose_context")?.loseContext();
      webgl = !!gl;
    } catch {
      webgl = false;
    }
  }
  return webgl;
}

const FLOOR_M = 60; // the floor's side, in metres: one grid square per metre

/** One 1 m floor tile: the floor colour with a lighter line along two edges. */
function gridTexture(): THREE.Texture {
  const px = 128;
  const c = document.createElement("canvas");
  c.width = c.height = px;
  const g = c.getContext("2d");
  if (g) {
    g.fillStyle = "#20252f";
    g.fillRect(0, 0, px, px);
    g.fillStyle = "#4a5366";
    g.fillRect(0, 0, px, 3);
    g.fillRect(0, 0, 3, px);
  }
  const t = new THREE.CanvasTexture(c);
  t.wrapS = t.wrapT = THREE.RepeatWrapping;
  t.repeat.set(FLOOR_M, FLOOR_M);
  t.colorSpace = THREE.SRGBColorSpace;
  return t;
}

export class Player {
  static renders = 0; // frames drawn by all players (a still scene is not redrawn)
  readonly canvas: HTMLCanvasElement;
  private followRoot = true;
  private readonly renderer: THREE.WebGLRenderer;
  private readonly scene = new THREE.Scene();
  private readonly camera = new THREE.PerspectiveCamera(40, 1, 0.05, 200);
  private readonly controls: OrbitControls;
  private readonly sun: THREE.DirectionalLight;
  private readonly jointMeshes: THREE.Mesh[] = [];
  private readonly boneMeshes: (THREE.Mesh | null)[] = [];
  private readonly stick = new THREE.Group(); // the joints and bones
  private readonly body: Body;
  private readonly legend: HTMLElement;
  private shown: Show = "body";
  private rots: Float64Array | null | undefined; // the motion's joint rotations (undefined: not yet computed)
  private readonly trajectory: THREE.Line;
  private readonly rootMarker: THREE.Mesh;
  private motion: PlayerMotion | null = null;
  private frame = 0;
  private readonly J: number;
  private readonly resize: ResizeObserver;
  private dirty = true;

  /** Needs WebGL (webglAvailable). */
  constructor(canvas: HTMLCanvasElement, private readonly skel: SkeletonSpec) {
    this.canvas = canvas;
    this.J = skel.parents.length;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.shadowMap.enabled = true;
    this.renderer.shadowMap.type = THREE.PCFSoftShadowMap;
    this.scene.background = new THREE.Color(0x161a22);
    this.scene.fog = new THREE.Fog(0x161a22, 12, 30);

    this.scene.add(new THREE.HemisphereLight(0xdde6ff, 0x30343c, 1.6));
    this.sun = new THREE.DirectionalLight(0xffffff, 2.2);
    this.sun.position.set(3, 6, 2);
    this.sun.castShadow = true;
    this.sun.shadow.mapSize.set(1024, 1024);
    Object.assign(this.sun.shadow.camera, { left: -3, right: 3, top: 3, bottom: -3, near: 0.5, far: 20 });
    this.scene.add(this.sun, this.sun.target);

    // the floor: 60 m square, its 1 m grid drawn into a repeated texture (mipmapped, so far lines
    // fade instead of flickering)
    const ground = new THREE.Mesh(new THREE.PlaneGeometry(FLOOR_M, FLOOR_M), new THREE.MeshStandardMaterial({ color: 0xffffff, map: gridTexture(), roughness: 1 }));
    ground.rotation.x = -Math.PI / 2;
    ground.receiveShadow = true;
    this.scene.add(ground);

    const chainOf = new Array<number>(this.J).fill(2);
    skel.kinematic_chain.forEach((chain, c) => chain.slice(1).forEach((j) => (chainOf[j] = c)));
    const jointGeo = new THREE.SphereGeometry(0.028, 16, 12);
    const boneGeo = new THREE.CylinderGeometry(0.022, 0.016, 1, 10);
    boneGeo.translate(0, 0.5, 0); // from the parent (y = 0) to the child (y = 1)
    for (let j = 0; j < this.J; j++) {
      const colour = CHAIN_COLOURS[chainOf[j] % CHAIN_COLOURS.length];
      const jm = new THREE.Mesh(jointGeo, new THREE.MeshStandardMaterial({ color: 0xf4f4f4, roughness: 0.4 }));
      jm.castShadow = true;
      this.stick.add(jm);
      this.jointMeshes.push(jm);
      if (skel.parents[j] < 0) {
        this.boneMeshes.push(null);
        continue;
      }
      const bm = new THREE.Mesh(boneGeo, new THREE.MeshStandardMaterial({ color: colour, roughness: 0.55 }));
      bm.castShadow = true;
      this.stick.add(bm);
      this.boneMeshes.push(bm);
    }
    const head = skel.joint_names.indexOf("head");
    if (head >= 0) this.jointMeshes[head].scale.setScalar(2.6);
    this.body = new Body(skel);
    this.scene.add(this.stick, this.body.root);
    // which colour is which side, in a corner of the player (shown with the body)
    this.legend = document.createElement("div");
    this.legend.className = "body-legend";
    this.legend.dataset.testid = "body-legend";
    for (const side of ["left", "right"] as const) {
      const dot = document.createElement("span");
      dot.textContent = "●";
      dot.style.color = `#${SIDE_COLOURS[side].toString(16).padStart(6, "0")}`;
      this.legend.append(dot, ` ${side} `);
    }
    canvas.after(this.legend);

    this.trajectory = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0xffc857 }));
    this.scene.add(this.trajectory);
    this.rootMarker = new THREE.Mesh(new THREE.RingGeometry(0.06, 0.09, 24), new THREE.MeshBasicMaterial({ color: 0xffc857, side: THREE.DoubleSide }));
    this.rootMarker.rotation.x = -Math.PI / 2;
    this.scene.add(this.rootMarker);

    this.camera.position.set(2.0, 1.55, 2.9);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0, 0.9, 0);
    this.controls.enableDamping = true;
    this.controls.maxPolarAngle = Math.PI * 0.495;
    this.controls.minDistance = 1;
    this.controls.maxDistance = 15;
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.controls.update();

    this.resize = new ResizeObserver(() => this.fit());
    this.resize.observe(canvas.parentElement ?? canvas);
    this.fit();
  }

  /** After its canvas moved to another element (a player reused in a new cell): size to the new one. */
  reparent(): void {
    this.resize.disconnect();
    this.resize.observe(this.canvas.parentElement ?? this.canvas);
    this.canvas.after(this.legend);
    this.fit();
  }

  /** What the player draws: the body (default), the skeleton, or both (the body see-through). */
  get show(): Show {
    return this.shown;
  }

  set show(s: Show) {
    if (s === this.shown) return;
    this.shown = s;
    this.body.translucent = s === "both";
    this.applyVisibility();
    const f = this.frame;
    this.frame = -1; // pose what is shown now
    if (this.motion) this.setFrame(Math.max(0, f));
  }

  private applyVisibility(): void {
    const on = !!this.motion;
    this.stick.visible = on && this.shown !== "body";
    this.body.root.visible = on && this.shown !== "skeleton";
    this.rootMarker.visible = on;
    this.legend.hidden = !this.body.root.visible;
    this.canvas.dataset.show = this.shown;
    this.dirty = true; // shown or hidden: drawn once (a still scene is not redrawn, so an idle page costs no CPU)
  }

  /** The motion's joint rotations for the body, computed once per motion when first needed. */
  private rotations(): Float64Array | null {
    if (this.rots !== undefined) return this.rots;
    this.rots = null;
    const m = this.motion;
    if (m && this.body.rigid && this.skel.rig) {
      try {
        this.rots = jointRotations(m.joints, m.frames, this.skel.parents, this.skel.rig);
      } catch (e) {
        console.warn(`the body falls back to one shape per bone: ${(e as Error).message}`);
      }
    }
    return this.rots;
  }

  private fit(): void {
    const el = this.canvas.parentElement ?? this.canvas;
    const w = Math.max(1, el.clientWidth);
    const h = Math.max(1, el.clientHeight);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  setMotion(m: PlayerMotion | null): void {
    this.motion = m;
    this.frame = -1;
    this.rots = undefined;
    this.applyVisibility();
    const pts: THREE.Vector3[] = [];
    if (m) for (let t = 0; t < m.frames; t++) pts.push(new THREE.Vector3(m.joints[t * this.J * 3], 0.004, m.joints[t * this.J * 3 + 2]));
    this.trajectory.geometry.dispose();
    this.trajectory.geometry = new THREE.BufferGeometry().setFromPoints(pts);
    if (m && this.followRoot) {
      // start framed on the first pose
      const [x, z] = [m.joints[0], m.joints[2]];
      const d = new THREE.Vector3(x - this.controls.target.x, 0, z - this.controls.target.z);
      this.controls.target.add(d);
      this.camera.position.add(d);
    } else this.frameWhole();
    this.setFrame(0);
  }

  /** The same motion, grown or changed (a timeline's next segment): new joints, the frame shown
   * kept (clamped), the camera where it is. */
  updateMotion(m: PlayerMotion): void {
    if (!this.motion) return this.setMotion(m);
    const f = Math.max(0, this.frame);
    this.motion = m;
    this.rots = undefined;
    const pts: THREE.Vector3[] = [];
    for (let t = 0; t < m.frames; t++) pts.push(new THREE.Vector3(m.joints[t * this.J * 3], 0.004, m.joints[t * this.J * 3 + 2]));
    this.trajectory.geometry.dispose();
    this.trajectory.geometry = new THREE.BufferGeometry().setFromPoints(pts);
    if (!this.followRoot) this.frameWhole(); // Follow off frames the whole motion, which grew
    this.frame = -1; // pose the new joints
    this.setFrame(f);
    this.dirty = true;
  }

  /** On: the camera follows the root. Off: it frames the whole motion, from where it looks now. */
  get follow(): boolean {
    return this.followRoot;
  }

  set follow(on: boolean) {
    this.followRoot = on;
    if (!on) this.frameWhole();
  }

  private frameWhole(): void {
    const m = this.motion;
    if (!m) return;
    const dir = this.camera.position.clone().sub(this.controls.target);
    const f = frameMotion(m.joints, m.frames, this.J, [dir.x, dir.y, dir.z], this.camera.fov, this.camera.aspect);
    this.controls.target.set(...f.target);
    this.camera.position.set(...f.position);
    const d = this.camera.position.distanceTo(this.controls.target);
    this.controls.maxDistance = Math.max(15, 1.5 * d);
    const fog = this.scene.fog as THREE.Fog; // the fog starts behind the whole motion
    fog.near = Math.max(12, 1.5 * d);
    fog.far = Math.max(30, 3 * d);
    this.controls.update();
    this.dirty = true;
  }

  get frames(): number {
    return this.motion?.frames ?? 0;
  }

  private readonly up = new THREE.Vector3(0, 1, 0);
  private readonly a = new THREE.Vector3();
  private readonly b = new THREE.Vector3();

  setFrame(frame: number): void {
    const m = this.motion;
    if (!m) return;
    const f = Math.max(0, Math.min(m.frames - 1, Math.floor(frame)));
    if (f === this.frame) return;
    this.frame = f;
    const o = f * this.J * 3;
    const p = (j: number, v: THREE.Vector3): THREE.Vector3 => v.set(m.joints[o + 3 * j], m.joints[o + 3 * j + 1], m.joints[o + 3 * j + 2]);
    if (this.body.root.visible) {
      const r = this.rotations();
      this.body.pose(m.joints, f, r);
      const kind = r ? "rigid" : "bones"; // segments on the joints' frames, or one per bone
      if (this.canvas.dataset.body !== kind) this.canvas.dataset.body = kind;
    }
    for (let j = 0; j < this.J && this.stick.visible; j++) {
      p(j, this.jointMeshes[j].position);
      const bm = this.boneMeshes[j];
      if (!bm) continue;
      p(this.skel.parents[j], this.a);
      p(j, this.b).sub(this.a);
      const len = this.b.length();
      bm.position.copy(this.a);
      bm.scale.set(1, Math.max(len, 1e-4), 1);
      if (len > 1e-6) bm.quaternion.setFromUnitVectors(this.up, this.b.divideScalar(len));
    }
    const rx = m.joints[o];
    const rz = m.joints[o + 2];
    this.rootMarker.position.set(rx, 0.003, rz);
    this.sun.position.set(rx + 3, 6, rz + 2);
    this.sun.target.position.set(rx, 0, rz);
    this.dirty = true;
  }

  private lastRender = 0;

  /** Called once per animation frame (`now`: its time in ms). */
  render(now: number = performance.now()): void {
    const m = this.motion;
    const dt = this.lastRender ? Math.min(0.1, (now - this.lastRender) / 1000) : 0;
    this.lastRender = now;
    if (m && this.followRoot && this.frame >= 0) {
      // the camera eases towards the root (time constant FOLLOW_TAU s, whatever the frame rate) and
      // snaps within 1 mm: once paused, the scene is still again within ~1 s and is not redrawn
      const o = this.frame * this.J * 3;
      const ex = m.joints[o] - this.controls.target.x;
      const ez = m.joints[o + 2] - this.controls.target.z;
      const gap = Math.abs(ex) + Math.abs(ez);
      if (gap > 1e-6) {   // OrbitControls.update re-normalises the target: a few ulps of gap stay
        const snap = gap < 1e-3;
        const k = snap ? 1 : 1 - Math.exp(-dt / FOLLOW_TAU);
        this.controls.target.x += ex * k;
        this.controls.target.z += ez * k;
        this.camera.position.x += ex * k;
        this.camera.position.z += ez * k;
        this.dirty = true;
      }
    }
    this.controls.update();
    if (!this.dirty) return;
    this.dirty = false;
    Player.renders++;
    this.renderer.render(this.scene, this.camera);
  }

  dispose(): void {
    this.resize.disconnect();
    this.controls.dispose();
    this.renderer.dispose();
    this.renderer.forceContextLoss(); // browsers cap live WebGL contexts (~16): give this one back now
  }
}
