"""The t2m body the corpus is built on: joint indices, bone lengths, forward kinematics from bone
directions, two-bone IK, yaw rotations and easing curves. Frame: y up, +z forward, +x = the
character's left (facing +z at frame 0). Everything is numpy, vectorised over frames."""
from __future__ import annotations

import numpy as np

from attt2m.motion.skeleton import T2M

PARENTS = np.asarray(T2M.parents)                          # (22,)
BONE = np.asarray(T2M.bone_lengths, dtype=np.float64)      # (22,) parent -> joint length, m

J = 22
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
L_FOOT, R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER = range(10, 18)
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = range(18, 22)
# left/right joint pairs (mirroring swaps them)
MIRROR = np.array([0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20])
SIDE = {"left": dict(hip=L_HIP, knee=L_KNEE, ankle=L_ANKLE, foot=L_FOOT, collar=L_COLLAR,
                     shoulder=L_SHOULDER, elbow=L_ELBOW, wrist=L_WRIST, sign=1.0),
        "right": dict(hip=R_HIP, knee=R_KNEE, ankle=R_ANKLE, foot=R_FOOT, collar=R_COLLAR,
                      shoulder=R_SHOULDER, elbow=R_ELBOW, wrist=R_WRIST, sign=-1.0)}
ANKLE_H = 0.045      # ankle height above the floor with the foot flat
FOOT_PITCH = np.arcsin(0.04 / 0.1434)   # ankle -> toe points slightly down (toe at ~0.5 cm)
FPS = 20


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def fk(root: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """root (T,3), dirs (T,22,3) unit bone directions (dirs[:,0] unused) -> joints (T,22,3)
    with the t2m bone lengths exactly."""
    joints = np.zeros(dirs.shape, dtype=np.float64)
    joints[:, 0] = root
    for j in range(1, J):
        joints[:, j] = joints[:, PARENTS[j]] + BONE[j] * unit(dirs[:, j])
    return joints


def bone_dirs(joints: np.ndarray) -> np.ndarray:
    """joints (T,22,3) -> unit bone directions (T,22,3) (index 0 = zeros)."""
    d = np.zeros_like(joints)
    d[:, 1:] = unit(joints[:, 1:] - joints[:, PARENTS[1:]])
    return d


def rot_y(theta: np.ndarray) -> np.ndarray:
    """(T,) yaw angles -> (T,3,3) rotations about +y (positive = counterclockwise seen from above,
    i.e. a left turn: +z turns towards +x)."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def rot_x(phi: np.ndarray) -> np.ndarray:
    """(T,) angles -> (T,3,3) rotations about +x (the left axis): positive tips +y towards +z,
    i.e. a forward bend."""
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros(np.shape(phi) + (3, 3))
    R[..., 0, 0], R[..., 1, 1], R[..., 1, 2], R[..., 2, 1], R[..., 2, 2] = 1.0, c, -s, s, c
    return R


def rot_z(psi: np.ndarray) -> np.ndarray:
    """(T,) angles -> (T,3,3) rotations about +z (forward axis): positive tips +y towards -x
    (a lean to the character's right)."""
    c, s = np.cos(psi), np.sin(psi)
    R = np.zeros(np.shape(psi) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R (T,3,3), v (T,3) or (3,) -> (T,3)."""
    return np.einsum("tij,tj->ti", R, np.broadcast_to(v, R.shape[:-1]))


def two_bone_ik(hip: np.ndarray, target: np.ndarray, a: float, b: float, pole: np.ndarray):
    """hip, target, pole (T,3): knee and end positions (T,3) for bone lengths a, b; the knee bends
    towards `pole`; an unreachable target is approached along the hip->target line."""
    d_vec = target - hip
    d = np.clip(np.linalg.norm(d_vec, axis=-1), abs(a - b) + 1e-4, a + b - 1e-4)
    u = unit(d_vec)
    v = unit(pole - np.sum(pole * u, -1, keepdims=True) * u)
    cos_a = np.clip((a * a + d * d - b * b) / (2 * a * d), -1.0, 1.0)
    knee = hip + a * (cos_a[:, None] * u + np.sqrt(1 - cos_a ** 2)[:, None] * v)
    return knee, hip + d[:, None] * u


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def envelope(t: np.ndarray, t0: float, t1: float, ramp: float) -> np.ndarray:
    """0 before t0, eases to 1 over `ramp` s, holds, eases back to 0 by t1."""
    ramp = max(min(ramp, (t1 - t0) / 2), 1e-3)
    return smoothstep((t - t0) / ramp) * smoothstep((t1 - t) / ramp)


def heading(joints: np.ndarray) -> np.ndarray:
    """joints (T,22,3) -> facing angle (T,) about +y, 0 = facing +z, from hips and shoulders
    (the HumanML3D rule: forward = up x (right - left))."""
    across = (joints[:, R_HIP] - joints[:, L_HIP]) + (joints[:, R_SHOULDER] - joints[:, L_SHOULDER])
    fwd = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return np.arctan2(fwd[:, 0], fwd[:, 2])


def mirror(joints: np.ndarray) -> np.ndarray:
    """Swap left and right and negate x (the left axis)."""
    m = joints[:, MIRROR].copy()
    m[..., 0] *= -1
    return m


def canonicalise(joints: np.ndarray) -> np.ndarray:
    """Put the lowest joint of the clip on the floor, the pelvis of frame 0 at x = z = 0 and the
    frame-0 facing on +z (what the HumanML3D pipeline does before feature extraction)."""
    j = joints - np.array([joints[0, 0, 0], joints[:, :, 1].min(), joints[0, 0, 2]])
    return np.einsum("ij,tkj->tki", rot_y(-heading(j[:1]))[0], j)
