"""BVH from joint positions (T, J, 3), metres, y up.

A skeleton with a rig (t2m, `rigid.py`): the joints' rotations are `rigid.joint_rotations`, the
offsets the rig's `rest_offsets` (rest pose: faces +z, left is +x). Forward kinematics of the file
gives `rigid.rigid_joints(joints)`, so for the joints the app and `attt2m generate` produce (already
rigid) re-reading the file gives them back within float error.

A skeleton without a rig (KIT): rotations by inverse kinematics, offsets `raw_offsets *
bone_lengths`. A joint with one child gets the smallest rotation turning the rest direction of its
bone into the observed one; a joint with several children the rotation that best aligns all its
child bones (Kabsch / `Rotation.align_vectors`), their rest directions fitted to the clip (their
mean direction in the joint's frame; lengths stay the skeleton's).

Every skeleton joint is a ROOT/JOINT (J of them; leaves get an End Site), channels: root
`Xposition Yposition Zposition Zrotation Yrotation Xrotation`, others `Zrotation Yrotation Xrotation`
(intrinsic Z-Y-X Euler angles in degrees). `read_bvh` + `bvh_positions` do the forward kinematics
back (used by the tests).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

END_SITE_LENGTH = 0.05  # metres along the leaf bone's rest direction


def _children(parents):
    ch = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            ch[p].append(j)
    return ch


def _swing(a: np.ndarray, v: np.ndarray) -> Rotation:
    """The smallest rotations turning unit a (3,) into unit v (T, 3)."""
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    axis = np.cross(np.broadcast_to(a, v.shape), v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(v @ a, -1.0, 1.0)
    angle = np.arctan2(s, c)
    perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    perp /= np.linalg.norm(perp)
    unit = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], perp)
    return Rotation.from_rotvec(unit * angle[:, None])


def _align(dirs: np.ndarray, obs: np.ndarray) -> Rotation:
    """Per frame the rotation best turning rest dirs (C, 3) into observed unit dirs (T, C, 3)."""
    return Rotation.from_quat(np.stack([Rotation.align_vectors(b, dirs)[0].as_quat() for b in obs]))


def fit(joints: np.ndarray, skel):
    """(T, J, 3) -> (global rotations: list of J Rotations over T frames, rest directions (J, 3)).
    Rest directions are the skeleton's, except the children of multi-child joints, whose directions
    are fitted to the clip (mean over frames in the joint's frame, two refinement passes)."""
    T, J, _ = joints.shape
    parents, children = list(skel.parents), _children(skel.parents)
    rest = np.asarray(skel.raw_offsets, np.float64).copy()
    nz = np.linalg.norm(rest, axis=-1) > 0
    rest[nz] /= np.linalg.norm(rest[nz], axis=-1, keepdims=True)
    G: list = [None] * J
    for j in sorted(range(J), key=lambda j: _depth(parents, j)):
        p = parents[j]
        R_parent = G[p] if p >= 0 else Rotation.identity(T)
        ch = children[j]
        if not ch:
            G[j] = R_parent
        elif len(ch) == 1:
            c = ch[0]
            G[j] = R_parent * _swing(rest[c], R_parent.inv().apply(joints[:, c] - joints[:, j]))
        else:
            obs = joints[:, ch] - joints[:, j:j + 1]                            # (T, C, 3)
            obs = obs / np.linalg.norm(obs, axis=-1, keepdims=True)
            dirs = rest[ch]
            for _ in range(2):
                R = _align(dirs, obs)
                local = np.stack([R.inv().apply(obs[:, k]) for k in range(len(ch))], 1).mean(0)  # (C, 3)
                dirs = local / np.linalg.norm(local, axis=-1, keepdims=True)
            rest[ch] = dirs
            G[j] = _align(dirs, obs)
    return G, rest


def _depth(parents, j):
    d = 0
    while parents[j] >= 0:
        j, d = parents[j], d + 1
    return d


def write_bvh(path, joints, skel, fps: float | None = None) -> Path:
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (skel.n_joints, 3):
        raise ValueError(f"write_bvh: joints must be (T, {skel.n_joints}, 3), got {joints.shape}")
    if len(joints) < 1 or not np.isfinite(joints).all():
        raise ValueError("write_bvh: joints must be a non-empty finite array")
    fps = float(fps or skel.fps)
    T, J, _ = joints.shape
    parents, children = list(skel.parents), _children(skel.parents)
    from .rigid import joint_rotations, rig_for

    rig = rig_for(skel)
    if rig is not None:
        G = [Rotation.from_matrix(m) for m in np.moveaxis(joint_rotations(joints, rig, parents), 1, 0)]
        offsets = np.asarray(rig.rest_offsets, np.float64)
        rest = offsets / np.maximum(np.linalg.norm(offsets, axis=-1, keepdims=True), 1e-12)
    else:
        G, rest = fit(joints, skel)
        offsets = rest * np.asarray(skel.bone_lengths, np.float64)[:, None]
    euler = np.zeros((T, J, 3))
    for j in range(J):
        local = G[j] if parents[j] < 0 else G[parents[j]].inv() * G[j]
        euler[:, j] = local.as_euler("ZYX", degrees=True)

    lines, order = ["HIERARCHY"], []

    def emit(j, depth):
        ind = "  " * depth
        order.append(j)
        kind = "ROOT" if parents[j] < 0 else "JOINT"
        lines.append(f"{ind}{kind} {skel.joint_names[j]}")
        lines.append(f"{ind}{{")
        off = np.zeros(3) if parents[j] < 0 else offsets[j]
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if parents[j] < 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            d = rest[j] * END_SITE_LENGTH
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET {d[0]:.6f} {d[1]:.6f} {d[2]:.6f}", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / fps:.8f}"]
    for t in range(T):
        vals = list(joints[t, 0])
        for j in order:
            vals += list(euler[t, j])
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


def read_bvh(path):
    """-> dict(names, parents, offsets (J, 3), channels [list per joint], frame_time, motion (T, C))."""
    tokens = Path(path).read_text().split()
    names, parents, offsets, channels = [], [], [], []
    stack, i = [], 0
    if tokens[0] != "HIERARCHY":
        raise ValueError(f"{path}: not a BVH file (no HIERARCHY)")
    i = 1
    pending_end = False
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append([])
            i += 2
        elif t == "End":
            pending_end = True
            i += 2
        elif t == "{":
            stack.append(-2 if pending_end else len(names) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            pending_end = False
            i += 1
        elif t == "OFFSET":
            if not pending_end:
                offsets[-1] = [float(x) for x in tokens[i + 1:i + 4]]
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            channels[-1] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            raise ValueError(f"{path}: unexpected token {t!r}")
    T = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    vals = np.array([float(x) for x in tokens[i + 6:]])
    C = sum(len(c) for c in channels)
    if vals.size != T * C:
        raise ValueError(f"{path}: {vals.size} motion values, expected {T} x {C}")
    return {"names": names, "parents": parents, "offsets": np.array(offsets), "channels": channels,
            "frame_time": frame_time, "motion": vals.reshape(T, C)}


def bvh_positions(bvh: dict) -> np.ndarray:
    """Forward kinematics of `read_bvh` output -> (T, J, 3) joint positions."""
    motion, T = bvh["motion"], bvh["motion"].shape[0]
    J = len(bvh["names"])
    pos = np.zeros((T, J, 3))
    G: list = [None] * J
    col = 0
    for j in range(J):                                  # file order = depth-first, parents first
        ch = bvh["channels"][j]
        data = motion[:, col:col + len(ch)]
        col += len(ch)
        rot_names = [c[0] for c in ch if c.endswith("rotation")]
        rot = Rotation.from_euler("".join(rot_names), data[:, [k for k, c in enumerate(ch) if c.endswith("rotation")]],
                                  degrees=True)
        p = bvh["parents"][j]
        if p < 0:
            pos[:, j] = data[:, [ch.index(f"{a}position") for a in "XYZ"]]
            G[j] = rot
        else:
            pos[:, j] = pos[:, p] + G[p].apply(bvh["offsets"][j])
            G[j] = G[p] * rot
    return pos
