"""Real motion capture: the DeepMimic clips shipped in the pybullet wheel
(`pybullet_data/data/motions/humanoid3d_*.txt`), forward kinematics on the DeepMimic humanoid
(`pybullet_data/humanoid/humanoid.urdf`, scaled 0.25), retargeted onto the t2m skeleton by bone
directions (so the t2m bone lengths hold exactly) and resampled to 20 fps.

The source has no spine joints, collars, toes or head point: spine1-3 follow the pelvis and chest
orientations, the collars and shoulders hang off the chest frame as in the t2m rest pose, the toes
point along each foot's forward axis, the head along the neck's."""
from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np

from .rig import (BONE, FOOT_PITCH, FPS, HEAD, L_ANKLE, L_COLLAR, L_ELBOW, L_FOOT, L_HIP, L_KNEE,
                  L_SHOULDER, L_WRIST, NECK, R_ANKLE, R_COLLAR, R_ELBOW, R_FOOT, R_HIP, R_KNEE,
                  R_SHOULDER, R_WRIST, SPINE1, SPINE2, SPINE3, canonicalise, fk, unit)

SCALE = 0.25
# DeepMimic humanoid joint offsets from the parent (URDF joint origins, unscaled); x fwd, y up, z right
OFFSETS = {
    "chest": (0, 0.944604, 0), "neck": (0, 0.895576, 0),
    "right_hip": (0, 0, 0.339548), "right_knee": (0, -1.686184, 0), "right_ankle": (0, -1.63948, 0),
    "right_shoulder": (-0.0962, 0.974, 0.73244), "right_elbow": (0, -1.099152, 0), "right_wrist": (0, -1.035788, 0),
    "left_hip": (0, 0, -0.339548), "left_knee": (0, -1.686184, 0), "left_ankle": (0, -1.63948, 0),
    "left_shoulder": (-0.0962, 0.974, -0.73244), "left_elbow": (0, -1.099152, 0), "left_wrist": (0, -1.035788, 0),
}
HEAD_OFFSET = (0, 0.7, 0)     # centre of the head sphere from the neck joint
# frame layout: duration, root pos (3), root quat (4), then per joint a quaternion or one angle
LAYOUT = [("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
          ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4),
          ("left_shoulder", 4), ("left_elbow", 1)]
PARENT = {"chest": "root", "neck": "chest", "right_hip": "root", "right_knee": "right_hip",
          "right_ankle": "right_knee", "right_shoulder": "chest", "right_elbow": "right_shoulder",
          "right_wrist": "right_elbow", "left_hip": "root", "left_knee": "left_hip",
          "left_ankle": "left_knee", "left_shoulder": "chest", "left_elbow": "left_shoulder",
          "left_wrist": "left_elbow"}
# DeepMimic axes (x fwd, y up, z right) -> t2m axes (x left, y up, z fwd)
M = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])

CLIPS = ["backflip", "cartwheel", "crawl", "dance_a", "dance_b", "getup_facedown", "getup_faceup",
         "roll", "spin", "spinkick"]
ACTION = {"backflip": "backflip", "cartwheel": "cartwheel", "crawl": "crawl", "dance_a": "dance",
          "dance_b": "dance", "getup_facedown": "getup", "getup_faceup": "getup", "roll": "roll",
          "spin": "spin", "spinkick": "spinkick"}


def motions_dir() -> Path:
    """The DeepMimic clips: $ATTT2M_MOCAP_DIR when set (a machine without pybullet, e.g. the GPU
    machine's carried copy: scripts/device_prepare.sh), else pybullet_data's."""
    if os.environ.get("ATTT2M_MOCAP_DIR"):
        return Path(os.environ["ATTT2M_MOCAP_DIR"])
    import pybullet_data
    return Path(pybullet_data.getDataPath()) / "data" / "motions"


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(T,4) w, x, y, z -> (T,3,3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def angle_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def read_clip(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A DeepMimic file -> (frame times (T,), frames (T,43))."""
    try:
        data = json.loads(Path(path).read_text())
        frames = np.asarray(data["Frames"], dtype=np.float64)
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"{path}: not a DeepMimic motion file ({e})") from e
    if frames.ndim != 2 or frames.shape[1] != 44:
        raise ValueError(f"{path}: field 'Frames' must be rows of 44 floats, got shape {frames.shape}")
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    return times, frames[:, 1:]


def deepmimic_fk(frames: np.ndarray) -> tuple[dict, dict]:
    """frames (T,43) -> global positions and rotations per DeepMimic joint (in DeepMimic axes)."""
    pos = {"root": frames[:, 0:3]}
    rot = {"root": quat_to_mat(frames[:, 3:7])}
    local, k = {}, 7
    for name, n in LAYOUT:
        local[name] = quat_to_mat(frames[:, k:k + 4]) if n == 4 else angle_z(frames[:, k])
        k += n
    for name in OFFSETS:   # parents come first in OFFSETS order
        p = PARENT[name]
        pos[name] = pos[p] + np.einsum("tij,j->ti", rot[p], SCALE * np.asarray(OFFSETS[name]))
        rot[name] = rot[p] @ local[name] if name in local else rot[p]
    pos["head"] = pos["neck"] + np.einsum("tij,j->ti", rot["neck"], SCALE * np.asarray(HEAD_OFFSET))
    return pos, rot


def retarget(pos: dict, rot: dict) -> tuple[np.ndarray, np.ndarray]:
    """DeepMimic FK -> (root (T,3), t2m bone directions (T,22,3)), in t2m axes."""
    T = len(pos["root"])
    P = {k: v @ M.T for k, v in pos.items()}
    R = {k: M @ v @ M.T for k, v in rot.items()}
    app = lambda Rm, d: np.einsum("tij,j->ti", Rm, unit(np.asarray(d, float)))
    d = np.zeros((T, 22, 3))
    for s, g, hip, knee, ankle, foot in (("left", 1, L_HIP, L_KNEE, L_ANKLE, L_FOOT),
                                          ("right", -1, R_HIP, R_KNEE, R_ANKLE, R_FOOT)):
        d[:, hip] = app(R["root"], (0.6 * g, -0.78, -0.1))
        d[:, knee] = unit(P[f"{s}_knee"] - P[f"{s}_hip"])
        d[:, ankle] = unit(P[f"{s}_ankle"] - P[f"{s}_knee"])
        d[:, foot] = app(R[f"{s}_ankle"], (0.0, -np.sin(FOOT_PITCH), np.cos(FOOT_PITCH)))
    d[:, SPINE1] = app(R["root"], (0, 0.95, -0.3))
    d[:, SPINE2] = unit(app(R["root"], (0, 0.98, 0.2)) + app(R["chest"], (0, 0.98, 0.2)))
    d[:, SPINE3] = app(R["chest"], (0, 1, 0.05))
    d[:, NECK] = app(R["chest"], (0, 0.97, 0.1))
    d[:, HEAD] = app(R["neck"], (0, 0.85, 0.5))
    for s, g, collar, shoulder, elbow, wrist in (("left", 1, L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST),
                                                  ("right", -1, R_COLLAR, R_SHOULDER, R_ELBOW, R_WRIST)):
        d[:, collar] = app(R["chest"], (0.53 * g, 0.85, -0.05))
        d[:, shoulder] = app(R["chest"], (0.88 * g, -0.44, -0.12))
        d[:, elbow] = unit(P[f"{s}_elbow"] - P[f"{s}_shoulder"])
        d[:, wrist] = unit(P[f"{s}_wrist"] - P[f"{s}_elbow"])
    return P["root"], d


def resample(times: np.ndarray, root: np.ndarray, dirs: np.ndarray, fps: float = FPS,
             rate: float = 1.0, warp: tuple | None = None) -> np.ndarray:
    """Source-rate root + bone directions -> joints at `fps`, played `rate` times as fast;
    `warp` = (depth < 1, cycles, phase): the pace also swings by +-depth, `cycles` times over the
    clip, which keeps its start, end and length."""
    t_new = np.arange(0.0, times[-1] / rate + 1e-9, 1.0 / fps) * rate
    if warp:
        depth, cycles, phase = warp
        T, k = times[-1], 2 * np.pi * cycles / times[-1]
        t_new = np.clip(t_new + depth / k * (np.sin(k * t_new + phase) - np.sin(phase)), 0.0, T)
    i = np.clip(np.searchsorted(times, t_new, side="right") - 1, 0, len(times) - 2)
    w = ((t_new - times[i]) / (times[i + 1] - times[i]))[:, None]
    r = root[i] * (1 - w) + root[i + 1] * w
    d = unit(dirs[i] * (1 - w[..., None]) + dirs[i + 1] * w[..., None])
    return fk(r, d)


@functools.lru_cache(maxsize=None)
def _source(clip: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    times, frames = read_clip(motions_dir() / f"humanoid3d_{clip}.txt")
    root, dirs = retarget(*deepmimic_fk(frames))
    return times, root, dirs


def load_t2m(clip: str, rate: float = 1.0, warp: tuple | None = None) -> np.ndarray:
    """A whole clip on the t2m skeleton at 20 fps, canonicalised: (T,22,3)."""
    times, root, dirs = _source(clip)
    return canonicalise(lock_feet(canonicalise(resample(times, root, dirs, rate=rate, warp=warp))))


def tiled(clip: str, cycles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A looping clip repeated `cycles` times (the root carried on by each cycle's travel)."""
    times, root, dirs = _source(clip)
    n = len(times) - 1
    step = root[-1] - root[0]
    step[1] = 0.0
    dur = times[-1]
    ts = np.concatenate([times[:n] + c * dur for c in range(cycles)] + [[cycles * dur]])
    rs = np.concatenate([root[:n] + c * step for c in range(cycles)] + [root[-1:] + (cycles - 1) * step])
    ds = np.concatenate([dirs[:n]] * cycles + [dirs[-1:]])
    return ts, rs, ds


def locomotion_base(a: dict, n: int, rng) -> np.ndarray:
    """The motion-capture walk as a base for `a` (walk forward / backward = time-reversed),
    time-warped to the labelled speed, `n` frames, canonicalised."""
    from .procedural import BACKWARD_SPEED, GAITS
    times, root, dirs = _source("walk")
    v_src = np.hypot(*(root[-1] - root[0])[[0, 2]]) / times[-1]
    v = GAITS["walk"]["speed"][a["speed"]] * (BACKWARD_SPEED if a["direction"] == "backward" else 1.0)
    rate = v / v_src
    cycles = int(np.ceil(n / FPS * rate / times[-1])) + 1
    ts, rs, ds = tiled("walk", cycles)
    j = resample(ts, rs, ds, rate=rate)
    k = int(rng.integers(0, max(1, len(j) - n)))
    j = j[k:k + n]
    if a["direction"] == "backward":
        j = j[::-1]
    return canonicalise(lock_feet(canonicalise(j)))


def layer_arms(base: np.ndarray, tl) -> np.ndarray:
    """Apply the arm layers of a procedural Timeline over a motion-capture base."""
    from .procedural import layer_arm
    j = base
    for side, U, F, w in tl.arms:
        j = layer_arm(j, side, U, F, w)
    return j


def lock_feet(joints: np.ndarray, h: float = 0.02, v_max: float = 0.6) -> np.ndarray:
    """Remove foot sliding of a retargeted clip: where an ankle is near its lowest level and slow,
    pin it at the middle of that contact span (eased in and out over 3 frames) and re-solve the
    leg by two-bone IK, the knee bending the way it did; the toe keeps its direction."""
    from .rig import two_bone_ik
    j = joints.copy()
    T = len(j)
    for hip, knee, ankle, foot in ((L_HIP, L_KNEE, L_ANKLE, L_FOOT), (R_HIP, R_KNEE, R_ANKLE, R_FOOT)):
        a = j[:, ankle]
        speed = np.r_[0.0, np.linalg.norm(np.diff(a[:, [0, 2]], axis=0), axis=-1) * FPS]
        contact = (a[:, 1] < a[:, 1].min() + h) & (speed < v_max)
        target = a.copy()
        w = np.zeros(T)
        i = 0
        while i < T:
            if not contact[i]:
                i += 1
                continue
            k = i
            while k < T and contact[k]:
                k += 1
            mid = (i + k - 1) // 2
            target[i:k, [0, 2]] = a[mid, [0, 2]]
            w[i:k] = 1.0
            i = k
        # ease the weight at the edges of each span
        w = np.convolve(np.pad(w, 2, mode="edge"), np.ones(5) / 5, mode="valid")
        goal = a * (1 - w[:, None]) + target * w[:, None]
        toe_dir = unit(j[:, foot] - j[:, ankle])
        pole = j[:, knee] - (j[:, hip] + a) / 2
        kn, an = two_bone_ik(j[:, hip], goal, BONE[knee], BONE[ankle], pole)
        j[:, knee], j[:, ankle] = kn, an
        j[:, foot] = an + BONE[foot] * toe_dir
    return j
