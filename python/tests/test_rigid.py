"""The rigid skeleton and the foot lock (attt2m.motion.rigid) and the joints a decoded motion is shown
with (features.motion_joints)."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from attt2m.motion import features as F
from attt2m.motion import rigid as R
from attt2m.motion.bvh import bvh_positions, read_bvh, write_bvh
from attt2m.motion.skeleton import KIT, T2M

FIXTURE = Path(__file__).resolve().parents[2] / "web" / "test" / "fixtures" / "python.json"
PAR = T2M.parents
LENGTHS = np.linalg.norm(R.T2M_RIG.rest_offsets, axis=-1)


@pytest.fixture(scope="module")
def cases():
    """Decoded features (T, 263) float32 of the shipped model and their joints, as the web fixture holds them."""
    m = json.loads(FIXTURE.read_text())["motion"]
    return [(np.array(c["features"], np.float32).reshape(c["shape"]), np.array(c["joints"], np.float32).reshape(-1, 22, 3))
            for c in m["cases"]]


def bones(j):
    return np.linalg.norm(j[:, 1:] - j[:, list(PAR[1:])], axis=-1)  # (T, J-1)


def test_the_web_fixture_is_what_python_computes(cases):
    # web/test/recovery.test.ts checks recovery.ts against the same fixture, bit for bit
    for f, j in cases:
        np.testing.assert_array_equal(F.motion_joints(f), j)


def test_motion_joints_have_the_rigs_bone_lengths(cases):
    for f, _ in cases:
        raw = F.recover_joints(f)
        assert (bones(raw).max(0) - bones(raw).min(0)).max() > 0.05      # the decoder's bones stretch
        np.testing.assert_allclose(bones(F.motion_joints(f)), np.broadcast_to(LENGTHS[1:], (len(f), 21)), atol=1e-5)


def test_rigid_keeps_the_directions_of_single_child_bones(cases):
    f = cases[0][0]
    raw = F.recover_joints(f).astype(np.float64)
    rig = R.rigid_joints(raw, R.T2M_RIG, PAR)
    single = [c for c, p in enumerate(PAR) if p >= 0 and p not in (0, 9)]
    d0 = raw[:, single] - raw[:, [PAR[c] for c in single]]
    d1 = rig[:, single] - rig[:, [PAR[c] for c in single]]
    cos = (d0 * d1).sum(-1) / np.linalg.norm(d0, axis=-1) / np.linalg.norm(d1, axis=-1)
    assert cos.min() > 1 - 1e-12
    np.testing.assert_array_equal(rig[:, 0], raw[:, 0])                 # the root stays


def test_a_rigid_motion_is_a_fixed_point(cases):
    # rotations solved from rigid joints give the same joints back (the BVH relies on it)
    j = cases[1][1].astype(np.float64)
    G = R.joint_rotations(j, R.T2M_RIG, PAR)
    np.testing.assert_allclose(np.einsum("tjik,tjlk->tjil", G, G), np.broadcast_to(np.eye(3), G.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(G), 1.0, atol=1e-12)
    np.testing.assert_allclose(R.forward_kinematics(G, j[:, 0], R.T2M_RIG, PAR), j, atol=1e-6)


def test_the_rest_pose_has_identity_rotations():
    rest = R.forward_kinematics(np.broadcast_to(np.eye(3), (2, 22, 3, 3)), np.zeros((2, 3)), R.T2M_RIG, PAR)
    np.testing.assert_allclose(R.joint_rotations(rest, R.T2M_RIG, PAR), np.broadcast_to(np.eye(3), (2, 22, 3, 3)), atol=1e-12)
    assert rest[0, T2M.joint_names.index("head"), 1] > rest[0, T2M.joint_names.index("neck"), 1]   # head up
    assert rest[0, T2M.joint_names.index("left_hip"), 0] > 0                                      # left is +x


def test_feet_hold_still_while_down(cases):
    held = moved = slid = 0
    for f, j in cases:
        P = F.ground_feet(R.rigid_joints(R.smooth(F.recover_joints(f), R.T2M_RIG.smoothing), R.T2M_RIG, PAR), f)
        feet = list(T2M.feet_left) + list(T2M.feet_right)
        down = F.grounded_mask(P, f)
        for i, joint in enumerate(feet):
            for s, e in R._runs(down[:, i]):
                if e - s < 2:
                    continue
                step = np.linalg.norm(np.diff(j[s:e, joint], axis=0), axis=-1)       # (e-s-1,)
                held += int((step < 1e-4).sum())
                moved += int(len(step))
                slid += int((np.linalg.norm(np.diff(P[s:e, joint], axis=0), axis=-1) >= 1e-4).sum())
    assert moved > 40 and held / moved > 0.95, (held, moved)
    assert slid > moved / 2                              # unlocked, most of those steps moved


def test_lock_targets_blend_and_hold():
    P = np.zeros((20, 3))
    P[:, 0] = np.linspace(0, 0.19, 20)                  # slides 1 cm a frame along x
    P[:, 1] = np.r_[[0.2, 0.15, 0.1, 0.05], np.zeros(6), np.linspace(0.03, 0.3, 10)]
    down = np.zeros(20, bool)
    down[4:8] = True
    target, w = R.lock_targets(P, down, R.T2M_RIG)
    np.testing.assert_allclose(target[4:8], np.broadcast_to(P[4:8].mean(0), (4, 3)))
    assert (w[4:8] == 1).all()
    # in x and z the run grows over frames 8-9 (still within 2 cm of the lock's height), in y it does not
    assert (w[8:10, 0] == 1).all() and (w[8:10, 1] == 0).all()
    # then fades out over blend_frames in x and z (smoothstep), frames 10-12
    assert 0 < w[12, 0] < w[11, 0] < w[10, 0] < 1 and w[13, 0] == 0
    # before the run: fades in over blend_frames
    assert w[0, 0] == 0 and 0 < w[1, 0] < w[2, 0] < w[3, 0] < 1


def test_two_bone_ik_reaches_and_keeps_lengths():
    rng = np.random.default_rng(0)
    H = rng.normal(size=(50, 3))
    K = H + rng.normal(size=(50, 3))
    target = H + rng.normal(scale=0.4, size=(50, 3))
    knee, ankle = R.two_bone_ik(H, K, target, target, 0.4, 0.45)
    np.testing.assert_allclose(np.linalg.norm(knee - H, axis=-1), 0.4, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ankle - knee, axis=-1), 0.45, atol=1e-12)
    reach = np.linalg.norm(target - H, axis=-1)
    ok = (reach < 0.85 * (1 - 1e-6)) & (reach > 0.05 + 1e-6)
    assert ok.sum() > 20
    np.testing.assert_allclose(ankle[ok], target[ok], atol=1e-9)


def test_no_foot_goes_below_the_floor(cases):
    for f, j in cases:
        assert j[..., 1].min() > -1e-3


def test_kit_has_no_rig():
    assert R.rig_for(KIT) is None and T2M.rig() is not None and KIT.rig() is None
    feats = np.zeros((30, KIT.feature_dim), np.float32)
    feats[:, 3] = 900.0
    feats[:, 4:4 + 60] = np.tile(np.asarray(KIT.offsets[1:], np.float32).reshape(-1) * 1000, (30, 1))
    np.testing.assert_array_equal(F.motion_joints(feats, KIT), F.ground_feet(F.recover_joints(feats, KIT), feats, KIT))


def test_bvh_gives_the_apps_joints_back_within_a_millimetre(cases, tmp_path):
    for k, (_, j) in enumerate(cases):
        b = read_bvh(write_bvh(tmp_path / f"{k}.bvh", j, T2M))
        order = [T2M.joint_names.index(n) for n in b["names"]]
        err = np.abs(bvh_positions(b) - j[:, order]).max()
        assert err < 1e-3, err
        np.testing.assert_allclose(np.sort(np.linalg.norm(b["offsets"][1:], axis=-1)), np.sort(LENGTHS[1:]), atol=1e-6)


def test_smooth_is_the_kernel_with_clamped_ends():
    x = np.arange(6, dtype=np.float64)[:, None] ** 2
    y = R.smooth(x, (0.25, 0.5, 0.25))
    assert y[0, 0] == 0.25 * 0 + 0.5 * 0 + 0.25 * 1
    assert y[3, 0] == 0.25 * 4 + 0.5 * 9 + 0.25 * 16
    assert y[5, 0] == 0.25 * 16 + 0.5 * 25 + 0.25 * 25
    np.testing.assert_array_equal(R.smooth(x, (1.0,)), x)


def test_rig_dict_round_trips_through_the_manifest_fields():
    d = R.T2M_RIG.to_dict()
    assert len(d["rest_offsets"]) == 22 and len(d["smoothing"]) % 2 == 1
    assert {tuple(leg[2:]) for leg in d["legs"]} == {tuple(T2M.feet_left), tuple(T2M.feet_right)}
    rig = dataclasses.replace(R.T2M_RIG, legs=())
    f = np.zeros((10, 263), np.float32)
    P = np.random.default_rng(1).normal(size=(10, 22, 3))
    np.testing.assert_array_equal(R.lock_feet(P, f, rig, T2M), P)
