import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from attt2m.motion.bvh import bvh_positions, read_bvh, write_bvh
from attt2m.motion.rigid import T2M_RIG, rigid_joints
from attt2m.motion.skeleton import KIT, T2M

BLENDER = shutil.which("blender")
# Debian's Blender 3.4 runs Python 3.11, where its BVH importer's open(path, 'rU') fails: patch the mode.
BLENDER_SCRIPT = r'''
import bpy, builtins, json, sys
import io_anim_bvh.import_bvh as ib
ib.open = lambda p, m="r", *a, **k: builtins.open(p, m.replace("U", ""), *a, **k)
bpy.ops.wm.read_factory_settings(use_empty=True)
path, frames = sys.argv[-2], json.loads(sys.argv[-1])
bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True)
arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
sc = bpy.context.scene
heads = {}
for f in frames:
    sc.frame_set(int(arm.animation_data.action.frame_range[0]) + f)
    heads[f] = {pb.name: list(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
print("RESULT" + json.dumps({"bones": [b.name for b in arm.data.bones], "fps": sc.render.fps / sc.render.fps_base,
                             "range": list(arm.animation_data.action.frame_range), "heads": heads}))
'''


def ordered(bvh, skel):
    return [skel.joint_names.index(n) for n in bvh["names"]]


def test_roundtrip_on_a_real_clip(humanml3d_dir, tmp_path):
    j = np.load(humanml3d_dir / "new_joints" / "000000.npy")                 # (116, 22, 3)
    p = write_bvh(tmp_path / "a.bvh", j, T2M)
    b = read_bvh(p)
    assert len(b["names"]) == 22 and sorted(b["names"]) == sorted(T2M.joint_names)
    assert b["motion"].shape == (116, 6 + 21 * 3) and b["frame_time"] == pytest.approx(0.05)
    bone = np.linalg.norm(b["offsets"][1:], axis=1)
    np.testing.assert_allclose(sorted(bone), sorted(T2M.bone_lengths[1:]), atol=1e-6)
    pos = bvh_positions(b)
    # the file is the rigid skeleton of the clip: the rig's rest offsets, the clip's rotations
    np.testing.assert_allclose(pos, rigid_joints(j, T2M_RIG, T2M.parents)[:, ordered(b, T2M)], atol=1e-4)
    # ... which differs from the clip only where the rig's pelvis and chest are stiffer than the clip's
    assert np.abs(pos - j[:, ordered(b, T2M)]).max() < 0.05


def test_bone_directions_exact_for_other_lengths(tmp_path):
    rng = np.random.default_rng(0)
    # a synthetic pose sequence: random joint rotations, bones 10% longer than the skeleton's
    from attt2m.motion.features import forward_kinematics
    from attt2m.motion.quaternion import qnormalize

    q = qnormalize(np.concatenate([np.ones((10, 22, 1)), rng.normal(scale=0.3, size=(10, 22, 3))], -1))
    root = np.stack([np.linspace(0, 1, 10), np.full(10, 0.9), np.zeros(10)], -1)
    j = forward_kinematics(q, root, T2M) * 1.1                               # bones 10% longer
    b = read_bvh(write_bvh(tmp_path / "s.bvh", j, T2M, fps=30))
    assert b["frame_time"] == pytest.approx(1 / 30)
    pos = bvh_positions(b)[:, np.argsort(ordered(b, T2M))]                  # back to skeleton order
    for c, p in enumerate(T2M.parents):
        if p < 0 or p in (0, 9):                                             # multi-child joints: fitted
            continue
        d0 = j[:, c] - j[:, p]
        d1 = pos[:, c] - pos[:, p]
        cos = (d0 * d1).sum(-1) / np.linalg.norm(d0, axis=-1) / np.linalg.norm(d1, axis=-1)
        assert cos.min() > 1 - 1e-8, T2M.joint_names[c]
    np.testing.assert_allclose(pos[:, 0], j[:, 0], atol=1e-6)


def test_kit_and_bad_input(tmp_path):
    from attt2m.motion.features import forward_kinematics

    q = np.zeros((3, 21, 4))
    q[..., 0] = 1
    j = forward_kinematics(q, np.zeros((3, 3)) + [0, 1, 0], KIT)
    b = read_bvh(write_bvh(tmp_path / "k.bvh", j, KIT))
    assert len(b["names"]) == 21 and b["frame_time"] == pytest.approx(0.08)
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        write_bvh(tmp_path / "x.bvh", np.zeros((3, 21, 3)), T2M)


@pytest.mark.skipif(BLENDER is None, reason="blender not installed (/usr/bin/blender)")
def test_blender_imports_it(humanml3d_dir, tmp_path):
    j = np.load(humanml3d_dir / "new_joints" / "000000.npy")
    p = write_bvh(tmp_path / "a.bvh", j, T2M)
    frames = [0, 57, 115]
    r = subprocess.run([BLENDER, "-b", "--factory-startup", "--python-expr", BLENDER_SCRIPT, "--", str(p),
                        json.dumps(frames)], capture_output=True, text=True, timeout=120)
    line = [l for l in r.stdout.splitlines() if l.startswith("RESULT")]
    assert line, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads(line[0][len("RESULT"):])
    assert sorted(res["bones"]) == sorted(T2M.joint_names)
    assert res["fps"] == pytest.approx(20.0)
    assert res["range"][1] - res["range"][0] + 1 == 116
    rigid = rigid_joints(j, T2M_RIG, T2M.parents)
    for f in frames:                                   # Blender is z up: (x, y, z) -> (x, -z, y)
        for name, h in res["heads"][str(f)].items():
            x, y, z = rigid[f, T2M.joint_names.index(name)]
            np.testing.assert_allclose(h, [x, -z, y], atol=1e-4, err_msg=f"{name} frame {f}")


REPO = Path(__file__).resolve().parents[2]
BVH_LOADER = REPO / "node_modules" / "three" / "examples" / "jsm" / "loaders" / "BVHLoader.js"
THREE_SCRIPT = r"""
import { readFileSync } from "node:fs";
import * as THREE from "three";
import { BVHLoader } from "three/examples/jsm/loaders/BVHLoader.js";
const res = new BVHLoader().parse(readFileSync(process.argv[2], "utf8"));
const bones = res.skeleton.bones;
const mixer = new THREE.AnimationMixer(bones[0]);
const frames = JSON.parse(process.argv[3]), heads = {};
const root = new THREE.Object3D(); root.add(bones[0]);
const action = mixer.clipAction(res.clip);
action.setLoop(THREE.LoopOnce, 1); action.clampWhenFinished = true; action.play();   // the last frame, not a wrap to 0
const frameTime = res.clip.tracks[0].times[1] - res.clip.tracks[0].times[0];
for (const f of frames) {
  mixer.setTime(f * frameTime);
  root.updateMatrixWorld(true);
  heads[f] = Object.fromEntries(bones.map(b => [b.name, b.getWorldPosition(new THREE.Vector3()).toArray()]));
}
console.log("RESULT" + JSON.stringify({ names: bones.map(b => b.name), frames: res.clip.tracks[0].times.length,
  frameTime, duration: res.clip.duration, heads }));
"""


@pytest.mark.skipif(shutil.which("node") is None or not BVH_LOADER.is_file(),
                    reason="node or node_modules/three missing (run npm ci at the repo root)")
def test_three_bvhloader_reads_it(humanml3d_dir, tmp_path):
    j = np.load(humanml3d_dir / "new_joints" / "000000.npy")                 # (116, 22, 3)
    p = write_bvh(tmp_path / "a.bvh", j, T2M)
    script = REPO / "node_modules" / ".attt2m-bvh-check.mjs"                # resolves "three" from the repo
    script.write_text(THREE_SCRIPT)
    frames = [0, 57, 115]
    r = subprocess.run(["node", str(script), str(p), json.dumps(frames)], capture_output=True, text=True,
                       timeout=60)
    line = [l for l in r.stdout.splitlines() if l.startswith("RESULT")]
    assert line, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads(line[0][len("RESULT"):])
    # three's loader adds an "ENDSITE" bone per End Site; the 22 real joints are the rest
    real = [n for n in res["names"] if not n.startswith("ENDSITE")]
    assert sorted(real) == sorted(T2M.joint_names)
    assert res["frames"] == 116
    assert res["frameTime"] == pytest.approx(0.05, abs=1e-6)
    rigid = rigid_joints(j, T2M_RIG, T2M.parents)
    for f in frames:
        for name in T2M.joint_names:
            np.testing.assert_allclose(res["heads"][str(f)][name], rigid[f, T2M.joint_names.index(name)],
                                       atol=1e-4, err_msg=f"{name} frame {f}")
