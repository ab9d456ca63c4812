"""research/plausibility.py's measures on motions whose answers are known."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from attt2m.motion.skeleton import T2M

RESEARCH = Path(__file__).resolve().parents[2] / "research"
sys.path.insert(0, str(RESEARCH))  # plausibility.py imports its sibling clips.py, as when run as a script
spec = importlib.util.spec_from_file_location("plausibility", RESEARCH / "plausibility.py")
P = importlib.util.module_from_spec(spec)
spec.loader.exec_module(P)


def rest_pose() -> np.ndarray:
    """(J, 3): each joint 0.1 m above its parent and 0.02 m to the side, the root 1 m up."""
    j = np.zeros((T2M.n_joints, 3))
    for k, p in enumerate(T2M.parents):
        j[k] = [0.0, 1.0, 0.0] if p < 0 else j[p] + [0.02 * (k % 3 - 1), -0.1 if k % 2 else 0.1, 0.0]
    return j


def test_a_rigid_motion_has_no_bone_change_and_a_stretched_one_does():
    T = 30
    rigid = np.repeat(rest_pose()[None], T, 0) + np.linspace(0, 1, T)[:, None, None] * [1.0, 0.0, 0.0]
    m = P.bone_lengths(rigid, T2M)
    assert max(m.values()) < 1e-9
    stretched = rigid.copy()
    k = T2M.joint_names.index("right_wrist")
    p = T2M.parents[k]
    stretched[:, k] = stretched[:, p] + (rigid[:, k] - rigid[:, p]) * np.linspace(1.0, 1.2, T)[:, None]
    m = P.bone_lengths(stretched, T2M)
    assert m["bone spread, largest"] == pytest.approx(0.2 / 1.1, rel=1e-6)   # (1.2 - 1.0) / the mean 1.1


def test_skating_counts_a_foot_sliding_on_the_floor():
    T, fps = 21, T2M.fps
    j = np.repeat(rest_pose()[None], T, 0)
    feet = [T2M.joint_names.index(n) for n in P.FOOT_JOINTS]
    j[:, feet, 1] = 0.02                                             # every foot joint on the floor
    assert P.skating(j, T2M) == 0.0                                  # standing still
    slide = feet[0]
    j[:, slide, 0] = np.arange(T) * 1.0 / fps                        # one joint slides at 1 m/s
    assert P.skating(j, T2M) == pytest.approx(1 / 4)                 # one of four joints, every frame
    j[:, slide, 1] = 0.2                                             # lifted: a step, not a skate
    assert P.skating(j, T2M) == 0.0


def test_penetration_and_jerk():
    T = 40
    j = np.repeat(rest_pose()[None], T, 0)
    j[:, :, 1] -= j[:, :, 1].min() + 0.01 * (np.arange(T) % 2)[:, None]   # every other frame 1 cm under
    below, where = P.penetration(j)
    assert below == pytest.approx(0.005) and where == pytest.approx(0.01)
    t = np.arange(T)[:, None, None] / T2M.fps
    assert P.jerk(j[:1].repeat(T, 0) + 3.0 * t ** 2, T2M.fps) == pytest.approx(0.0, abs=1e-6)  # constant acceleration
    assert P.jerk(j[:1].repeat(T, 0) + t ** 3 * [1.0, 0, 0], T2M.fps) == pytest.approx(6.0, rel=1e-6)
