import { describe, expect, it } from "vitest";
import { PerspectiveCamera, Vector3 } from "three";
import { frameMotion, type Vec3 } from "../src/stage";

// A synthetic motion: J joints on a vertical line 0..1.7 m, the root walking along a path.
function walk(frames: number, J: number, path: (t: number) => [number, number]): Float32Array {
  const a = new Float32Array(frames * J * 3);
  for (let t = 0; t < frames; t++) {
    const [x, z] = path(t / Math.max(1, frames - 1));
    for (let j = 0; j < J; j++) a.set([x + 0.1 * Math.sin(j), (1.7 * j) / (J - 1), z], (t * J + j) * 3);
  }
  return a;
}

/** NDC of every joint of every frame seen by a camera at the framing. */
function ndc(joints: Float32Array, target: Vec3, position: Vec3, fov: number, aspect: number): Vector3[] {
  const cam = new PerspectiveCamera(fov, aspect, 0.05, 500);
  cam.position.set(...position);
  cam.lookAt(new Vector3(...target));
  cam.updateMatrixWorld();
  const out: Vector3[] = [];
  for (let i = 0; i < joints.length; i += 3) out.push(new Vector3(joints[i], joints[i + 1], joints[i + 2]).project(cam));
  return out;
}

describe("frameMotion: with Follow off the camera sees the whole motion", () => {
  const J = 22;
  const cases: [string, Float32Array, number][] = [
    ["standing", walk(40, J, () => [0, 0]), 1.6],
    ["10 m straight walk", walk(200, J, (u) => [10 * u, -2 * u]), 1.6],
    ["a circle of 3 m radius", walk(180, J, (u) => [3 * Math.cos(6.283 * u), 3 * Math.sin(6.283 * u)]), 1.6],
    ["a tall narrow view of a long walk", walk(120, J, (u) => [8 * u, 0]), 0.6],
  ];
  for (const [name, joints, aspect] of cases) {
    it(`${name} (aspect ${aspect})`, () => {
      const dir: Vec3 = [2.0, 0.65, 2.9]; // the player's starting view
      const f = frameMotion(joints, joints.length / (3 * J), J, dir, 40, aspect);
      const pts = ndc(joints, f.target, f.position, 40, aspect);
      for (const p of pts) {
        expect(Math.abs(p.x)).toBeLessThan(1);
        expect(Math.abs(p.y)).toBeLessThan(1);
        expect(p.z).toBeLessThan(1); // in front of the camera, inside the far plane
      }
      // seen from the same direction it was looked from
      const d = new Vector3(...f.position).sub(new Vector3(...f.target)).normalize();
      expect(d.dot(new Vector3(...dir).normalize())).toBeCloseTo(1, 6);
      // and no farther than needed: along one axis the motion fills more than half the view
      const spread = Math.max(...pts.map((p) => Math.max(Math.abs(p.x), Math.abs(p.y))));
      expect(spread).toBeGreaterThan(0.6);
    });
  }
});
