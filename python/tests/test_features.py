"""HumanML3D features both ways: against the released clips, and round trips on synthetic motion."""
import dataclasses

import numpy as np
import pytest

from attt2m.motion import features as F
from attt2m.motion.quaternion import (cont6d_to_matrix, qbetween, qinv, qmul, qrot, quat_to_cont6d,
                               quat_to_matrix)
from attt2m.motion.skeleton import KIT, T2M

CLIPS = ("000000", "012314")


def load(humanml3d_dir, name):
    joints = np.load(humanml3d_dir / "new_joints" / f"{name}.npy")
    vecs = np.load(humanml3d_dir / "new_joint_vecs" / f"{name}.npy")
    return joints, vecs.astype(np.float64)


# --- against the released data -------------------------------------------------------------

@pytest.mark.parametrize("name", CLIPS)
def test_recover_matches_released_new_joints(humanml3d_dir, name):
    joints, vecs = load(humanml3d_dir, name)
    rec = F.recover_joints(vecs)
    assert rec.dtype == np.float32 and rec.shape == joints.shape
    np.testing.assert_allclose(rec, joints, atol=1e-5, rtol=0)


def group_error(a, b, skel=T2M):
    return {k: float(np.abs(a[:, s] - b[:, s]).max()) for k, s in skel.layout.items()}


@pytest.mark.parametrize("name", CLIPS)
def test_extract_reproduces_heading_free_groups_on_every_frame(humanml3d_dir, name):
    """new_joints has the T frames recovered from the T feature rows; the released features were
    extracted from a clip with one more frame, which only changes the time-smoothed heading
    (Gaussian, sigma 20 frames, 'nearest' edge) within 80 frames of the end. Quantities that do
    not depend on the heading must match everywhere, to float32 noise (1e-5)."""
    joints, vecs = load(humanml3d_dir, name)
    got = F.extract_features(joints).astype(np.float64)
    want = vecs[:-1]
    assert got.shape == want.shape == (len(joints) - 1, 263)
    L = T2M.layout
    np.testing.assert_array_equal(got[:, L["foot_contact"]], want[:, L["foot_contact"]])
    np.testing.assert_allclose(got[:, L["root_height"]], want[:, L["root_height"]], atol=1e-6)
    ric_g = got[:, L["ric"]].reshape(-1, 21, 3)
    ric_w = want[:, L["ric"]].reshape(-1, 21, 3)
    np.testing.assert_allclose(ric_g[..., 1], ric_w[..., 1], atol=1e-5)  # heights
    np.testing.assert_allclose(np.linalg.norm(ric_g[..., [0, 2]], axis=-1),
                               np.linalg.norm(ric_w[..., [0, 2]], axis=-1), atol=1e-5)  # radii
    v_g = got[:, L["local_velocity"]].reshape(-1, 22, 3)
    v_w = want[:, L["local_velocity"]].reshape(-1, 22, 3)
    np.testing.assert_allclose(np.linalg.norm(v_g, axis=-1), np.linalg.norm(v_w, axis=-1), atol=1e-5)
    np.testing.assert_allclose(v_g[..., 1], v_w[..., 1], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(got[:, L["root_linear_velocity"]], axis=-1),
                               np.linalg.norm(want[:, L["root_linear_velocity"]], axis=-1), atol=1e-5)
    # joint rotations that are not relative to the root heading (all but the first bone of
    # each chain: joints 1, 2, 3, 13, 14) are heading-free too; 6D entries are direction
    # cosines of bones, ill-conditioned where a bone is nearly opposite its rest direction
    # (the shortest-arc axis is then set by float32 noise), hence 1e-4 rather than 1e-5
    rot_g = got[:, L["rot6d"]].reshape(-1, 21, 6)
    rot_w = want[:, L["rot6d"]].reshape(-1, 21, 6)
    free = [j - 1 for j in range(1, 22) if j not in (1, 2, 3, 13, 14)]
    np.testing.assert_allclose(rot_g[:, free], rot_w[:, free], atol=1e-4)


@pytest.mark.parametrize("name", CLIPS)
def test_extract_reproduces_released_features(humanml3d_dir, name):
    """Every group, on the frames that the missing last frame cannot reach (more than 80 =
    4 sigma frames before the end): 1e-5 on positions, velocities and heading (float32 noise
    of the released pipeline, measured <= 2e-6), 1e-5 on 6D rotations (measured <= 8e-6),
    contacts exactly. Within the last 80 frames the heading-dependent groups can differ by
    up to ~1e-2 on a clip that turns at its end (012314): that is information (the dropped
    last frame) that new_joints no longer has, so 000000 (116 frames) gets 3e-4 there."""
    joints, vecs = load(humanml3d_dir, name)
    got = F.extract_features(joints).astype(np.float64)
    want = vecs[:-1]
    far = slice(0, len(got) - 80)
    if len(got) > 80:
        err = group_error(got[far], want[far])
        assert err["foot_contact"] == 0.0
        for k, e in err.items():
            assert e < 1e-5, (k, e)
    if name == "000000":  # the clip barely turns at its end: all frames close
        for k, e in group_error(got, want).items():
            assert e < 3e-4, (k, e)


# --- synthetic motion -----------------------------------------------------------------------

def axis_angle_quat(v):
    """(..., 3) rotation vectors -> (..., 4) quaternions."""
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / np.maximum(angle, 1e-12)
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def synthetic_motion(skel, T=90, turn=0.0, scale=1.0, seed=0):
    """Smooth random joint rotations about the rest pose, a root walking along a curve whose
    heading changes by `turn` radians over the clip; bone lengths x `scale`."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / skel.fps
    freq = rng.uniform(0.3, 1.5, size=(1, skel.n_joints, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, skel.n_joints, 3))
    local = axis_angle_quat(0.4 * np.sin(2 * np.pi * freq * t + phase))  # (T, J, 4)
    heading = np.linspace(0.0, turn, T) + 0.7
    local[:, 0] = axis_angle_quat(heading[:, None] * np.array([0.0, 1.0, 0.0]))
    step = qrot(local[:, 0], np.broadcast_to([0.0, 0.0, 0.03], (T, 3)))
    root = np.cumsum(step, axis=0) + np.array([1.5, 0.9, -2.0])
    root[:, 1] += 0.05 * np.sin(np.arange(T) / 3)
    big = type(skel)(**{**{f: getattr(skel, f) for f in ("name", "fps", "joint_names", "kinematic_chain",
                                                         "raw_offsets", "feet_left", "feet_right",
                                                         "face_joints", "leg_joints", "body_parts")},
                        "bone_lengths": skel.bone_lengths * scale})
    return F.forward_kinematics(local, root * scale, big)


def pairwise(j):
    return np.linalg.norm(j[:, :, None] - j[:, None, :], axis=-1)


@pytest.mark.parametrize("skel", [T2M, KIT])
def test_round_trip_synthetic(skel):
    joints = synthetic_motion(skel)
    feats = F.extract_features(joints, skel)
    assert feats.shape == (len(joints) - 1, skel.feature_dim) and feats.dtype == np.float32
    rec = F.recover_joints(feats, skel)
    np.testing.assert_allclose(rec, F.canonicalize(joints, skel)[:-1], atol=1e-5)
    # independent of canonicalize: the input already has the target bone lengths, so the
    # recovered motion is the input up to a rigid motion: all joint-joint distances agree
    np.testing.assert_allclose(pairwise(rec), pairwise(joints[:-1]), atol=1e-5)


def test_turning_around_twice_round_trips():
    """Heading through 180 degrees (twice round a circle): HumanML3D's raw arcsin flips sign
    there; our w >= 0 step keeps it (the one deliberate difference, see extract_features)."""
    joints = synthetic_motion(T2M, T=120, turn=4 * np.pi)
    rec = F.recover_joints(F.extract_features(joints))
    np.testing.assert_allclose(rec, F.canonicalize(joints)[:-1], atol=1e-4)
    # it really went round twice: the recovered body heading turns by ~4 pi (give or take the
    # random hip and shoulder swing of the synthetic pose)
    heading = np.unwrap(F.root_heading(rec))
    assert heading[-1] - heading[0] == pytest.approx(4 * np.pi * 118 / 119, abs=0.8)


def test_canonical_frame_and_invariance():
    joints = synthetic_motion(T2M, seed=3)
    pos = F.canonicalize(joints)
    assert pos[..., 1].min() == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(pos[0, 0, [0, 2]], 0.0, atol=1e-9)
    np.testing.assert_allclose(F.facing(pos[0]), [0.0, 0.0, 1.0], atol=1e-9)
    # moving and turning the whole clip about y does not change its features
    q = axis_angle_quat(np.array([0.0, 2.3, 0.0]))
    moved = qrot(q, joints) + np.array([4.0, 0.3, -1.0])
    np.testing.assert_allclose(F.extract_features(moved), F.extract_features(joints), atol=2e-5)


def test_uniform_skeleton_retargets_bone_lengths():
    big = synthetic_motion(T2M, scale=1.3, seed=4)
    pos = F.canonicalize(big)
    lengths = np.linalg.norm(pos[:, 1:] - pos[:, list(T2M.parents[1:])], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(T2M.bone_lengths[1:], lengths.shape), atol=1e-9)
    # same motion at the target size gives the same features
    np.testing.assert_allclose(F.extract_features(big), F.extract_features(synthetic_motion(T2M, seed=4)),
                               atol=2e-5)


def test_foot_contacts():
    pose = synthetic_motion(T2M, T=2, seed=5)[:1]
    still = np.repeat(pose, 12, axis=0)
    np.testing.assert_array_equal(F.extract_features(still)[:, T2M.layout["foot_contact"]], 1.0)
    # sliding 4 cm per frame: 0.0016 m^2 < 0.002 is contact, 5 cm (0.0025) is not
    for step, want in [(0.04, 1.0), (0.05, 0.0)]:
        moving = still + np.arange(12)[:, None, None] * np.array([step, 0.0, 0.0])
        np.testing.assert_array_equal(F.extract_features(moving)[:, T2M.layout["foot_contact"]], want)
    # one foot held still, the other lifted 10 cm per frame
    pos = np.repeat(pose, 5, axis=0)
    pos[:, list(T2M.feet_right), 1] += 0.1 * np.arange(5)[:, None]
    np.testing.assert_array_equal(F.foot_contacts(pos), np.tile([1.0, 1.0, 0.0, 0.0], (4, 1)))


def test_bad_input_errors():
    good = synthetic_motion(T2M, T=10)
    with pytest.raises(ValueError, match=r"\(T, 22, 3\).*\(10, 21, 3\)"):
        F.extract_features(good[:, :21])
    with pytest.raises(ValueError, match="at least 2 frames"):
        F.extract_features(good[:1])
    bad = good.copy()
    bad[4, 7, 1] = np.nan
    with pytest.raises(ValueError, match="frame 4, joint 7"):
        F.extract_features(bad)
    bad = good.copy()
    bad[2, 4] = bad[2, 1]
    with pytest.raises(ValueError, match="left_knee.*frame 2"):
        F.extract_features(bad)
    with pytest.raises(ValueError, match=r"\(T, 263\).*\(5, 251\)"):
        F.recover_joints(np.zeros((5, 251)))
    feats = np.zeros((5, 263))
    feats[3, 100] = np.inf
    with pytest.raises(ValueError, match="frame 3, dim 100"):
        F.recover_joints(feats)


def test_quaternion_helpers():
    rng = np.random.default_rng(7)
    q = axis_angle_quat(rng.normal(size=(50, 3)))
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(qrot(q, v), np.einsum("nij,nj->ni", quat_to_matrix(q), v), atol=1e-12)
    np.testing.assert_allclose(qrot(qmul(q, q[::-1]), v), qrot(q, qrot(q[::-1], v)), atol=1e-12)
    np.testing.assert_allclose(qrot(qmul(q, qinv(q)), v), v, atol=1e-12)
    np.testing.assert_allclose(cont6d_to_matrix(quat_to_cont6d(q)), quat_to_matrix(q), atol=1e-12)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    turned = qrot(qbetween(a, b), a)
    np.testing.assert_allclose(turned / np.linalg.norm(turned, axis=-1, keepdims=True),
                               b / np.linalg.norm(b, axis=-1, keepdims=True), atol=1e-12)
    # opposite vectors: a half turn about some perpendicular axis, not NaN
    np.testing.assert_allclose(qrot(qbetween(np.array([0.0, -1.0, 0.0]), np.array([0.0, 2.0, 0.0])),
                                    np.array([0.0, -1.0, 0.0])), [0.0, 1.0, 0.0], atol=1e-12)


# --- foot grounding (decoded motions) ----------------------------------------------------------

def _lift(feats, dy, skel=T2M):
    """The same features with the whole body raised by dy (T,) in y (root height and ric y)."""
    f = feats.copy()
    f[:, 3] += dy
    ric = skel.layout["ric"]
    f[:, ric.start + 1:ric.stop:3] += dy[:, None]
    return f


def _still(T=40):
    pose = synthetic_motion(T2M, T=2, seed=5)[:1]
    return F.extract_features(np.repeat(pose, T + 1, axis=0))  # every foot in contact


def test_ground_feet_removes_jitter_where_feet_are_in_contact():
    feats = _still()
    want = F.recover_joints(feats)
    jitter = 0.02 * np.random.default_rng(0).uniform(-1, 1, len(feats))
    jittered = _lift(feats, jitter)
    got = F.ground_feet(F.recover_joints(jittered), jittered)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-5)
    feet = list(T2M.feet_left) + list(T2M.feet_right)
    np.testing.assert_allclose(got[:, feet, 1].min(axis=1), 0.0, atol=1e-6)
    # motion_joints (rigid, grounded, feet locked): the feet of a still pose do not move at all
    shown = F.motion_joints(jittered)
    assert np.ptp(shown[:, feet], axis=0).max() < 1e-6
    assert np.abs(shown[:, feet, 1]).min() < 1e-6


def test_ground_feet_keeps_a_jump_whose_feet_read_in_contact():
    """HumanML3D contacts are velocity-only: still feet at a jump's apex read 'in contact'. The
    height gate keeps those frames in the air; their shift is interpolated from take-off to landing."""
    feats = _still(40)
    t = np.arange(40)
    lift = np.where((t >= 15) & (t <= 25), 0.4 * np.sin(np.pi * (t - 15) / 10), 0.0)
    jump = _lift(feats, lift)
    got = F.ground_feet(F.recover_joints(jump), jump)
    np.testing.assert_allclose(got, F.recover_joints(jump), atol=1e-5)  # the jump is unchanged
    ungated = F.ground_feet(F.recover_joints(jump), jump, dataclasses.replace(T2M, ground_gate=np.inf))
    assert ungated[20, 0, 1] == pytest.approx(F.recover_joints(feats)[20, 0, 1], abs=1e-5)  # pulled down


def test_ground_feet_interpolates_between_contacts_and_holds_the_ends():
    feats = _still(30)
    contact = T2M.layout["foot_contact"]
    feats[:, contact] = 0.0
    feats[[5, 15], contact] = 1.0  # grounded only at frames 5 and 15
    lifted = _lift(feats, np.linspace(0.0, 0.029, 30))  # 1 mm per frame (inside the gate)
    shift = F.recover_joints(lifted)[:, 0, 1] - F.ground_feet(F.recover_joints(lifted), lifted)[:, 0, 1]
    np.testing.assert_allclose(shift[:6], shift[5], atol=1e-6)  # held before the first contact
    np.testing.assert_allclose(shift[15:], shift[15], atol=1e-6)  # and after the last
    np.testing.assert_allclose(shift[5:16], np.linspace(shift[5], shift[15], 11), atol=1e-6)
    assert shift[15] - shift[5] == pytest.approx(0.010, abs=1e-5)
    # no grounded frame at all: nothing moves
    feats[:, contact] = 0.0
    np.testing.assert_array_equal(F.ground_feet(F.recover_joints(feats), feats), F.recover_joints(feats))


@pytest.mark.parametrize("name", CLIPS)
def test_ground_feet_barely_moves_real_motion(humanml3d_dir, name):
    _, vecs = load(humanml3d_dir, name)
    rec = F.recover_joints(vecs)
    shift = np.abs(rec[:, 0, 1] - F.ground_feet(rec, vecs)[:, 0, 1])
    # measured: median 0.8 / 1.0 cm (the toes in contact stand ~1 cm high in HumanML3D), 95th
    # percentile 4.2 / 3.3 cm (frames whose lowest foot joint marked in contact, a toe, stands 3-5 cm high)
    assert np.median(shift) < 0.015 and np.percentile(shift, 95) < 0.05, (np.median(shift), np.percentile(shift, 95))


def test_ground_feet_errors():
    feats = _still(10)
    with pytest.raises(ValueError, match=r"ground_feet: joints \(9, 22, 3\)"):
        F.ground_feet(F.recover_joints(feats)[:9], feats)
