"""HumanML3D motion features, both ways (numpy; float64 inside, float32 out).

extract_features: joints (T, J, 3) -> features (T-1, D), HumanML3D's `process_file`:
  1. uniform skeleton: inverse kinematics on the input, forward kinematics with the target bone
     lengths of `skel` (root trajectory scaled by the ratio of the leg bones);
  2. put on the floor (lowest joint over the clip at y = 0), root xz of frame 0 at the origin;
  3. turn about y so that frame 0 faces +z (across = right - left over hips and shoulders);
  4. root rotation r_rot (T,) from inverse kinematics with a time-smoothed forward direction;
     root angular velocity (y), root linear velocity (xz, in the root frame), root height;
  5. ric: joints relative to the root's xz, heading removed by r_rot;
  6. rot6d: local joint rotations of the inverse kinematics (first two matrix columns);
  7. local velocities: frame-to-frame joint displacement, heading removed by r_rot;
  8. foot contacts: squared displacement of heel and toe below `skel.contact_threshold`.
recover_joints: features (T, D) -> joints (T, J, 3) from root velocities + ric (HumanML3D's
  `recover_from_ric`, what produced the released `new_joints`).
ground_feet: joints + features -> joints stood on the floor where the features mark a foot in
  contact (decoded motions only).
motion_joints: decoded features -> the joints the product shows and the evaluation judges: rigid
  bones and locked feet (`rigid.py`).

See `skeleton.py` for the layout. Where this differs from HumanML3D, the docstring of the
function says so.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .quaternion import qbetween, qinv, qmul, qrot, quat_to_cont6d, yrot_quat
from .skeleton import T2M, Skeleton

UP = np.array([0.0, 1.0, 0.0])
FORWARD = np.array([0.0, 0.0, 1.0])
FORWARD_SMOOTHING = 20.0  # frames: sigma of the Gaussian over the IK forward direction


def _check_joints(joints, skel: Skeleton) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (skel.n_joints, 3):
        raise ValueError(f"joints must be (T, {skel.n_joints}, 3) for skeleton {skel.name}, "
                         f"got shape {joints.shape}")
    if len(joints) < 2:
        raise ValueError(f"joints need at least 2 frames to give features, got {len(joints)}")
    if not np.isfinite(joints).all():
        t, j = np.argwhere(~np.isfinite(joints))[0][:2]
        raise ValueError(f"joints contain NaN/inf (first at frame {t}, joint {j})")
    bones = np.linalg.norm(joints[:, 1:] - joints[:, list(skel.parents[1:])], axis=-1)  # (T, J-1)
    if bones.min() < 1e-6:
        t, j = np.unravel_index(np.argmin(bones), bones.shape)
        raise ValueError(f"joints: bone {skel.parents[j + 1]}->{j + 1} "
                         f"({skel.joint_names[j + 1]}) has zero length at frame {t}")
    return joints


def _check_features(features, skel: Skeleton) -> np.ndarray:
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != skel.feature_dim:
        raise ValueError(f"features must be (T, {skel.feature_dim}) for skeleton {skel.name}, "
                         f"got shape {features.shape}")
    if not np.isfinite(features).all():
        t, d = np.argwhere(~np.isfinite(features))[0]
        raise ValueError(f"features contain NaN/inf (first at frame {t}, dim {d})")
    return features


def across_direction(joints: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """(..., J, 3) -> (..., 3) unit vector from the body's left to its right, over hips and
    shoulders: (r_hip - l_hip) + (r_shoulder - l_shoulder)."""
    r_hip, l_hip, r_sdr, l_sdr = skel.face_joints
    a = joints[..., r_hip, :] - joints[..., l_hip, :] + joints[..., r_sdr, :] - joints[..., l_sdr, :]
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def facing(joints: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """(..., J, 3) -> (..., 3) unit horizontal direction the body faces: up x across."""
    f = np.cross(UP, across_direction(joints, skel))
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


def root_heading(joints: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """(..., J, 3) -> (...,) heading angle in radians about +y, 0 = facing +z, pi/2 = facing +x."""
    f = facing(joints, skel)
    return np.arctan2(f[..., 0], f[..., 2])


def _ik_forward(joints: np.ndarray, skel: Skeleton, smooth: bool) -> np.ndarray:
    """(T, J, 3) -> (T, 3) forward direction as HumanML3D's inverse kinematics computes it.
    Its hip term enters with the opposite sign of `across_direction` (HumanML3D unpacks the
    face joints as (l_hip, r_hip, ...) there), so the IK heading is set by the shoulders minus
    the hips. The released features are defined by it, so we keep it."""
    r_hip, l_hip, r_sdr, l_sdr = skel.face_joints
    a = joints[:, l_hip] - joints[:, r_hip] + joints[:, r_sdr] - joints[:, l_sdr]  # (T, 3)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    f = np.cross(UP, a)
    if smooth:
        f = gaussian_filter1d(f, FORWARD_SMOOTHING, axis=0, mode="nearest")
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


def inverse_kinematics(joints: np.ndarray, skel: Skeleton = T2M, smooth_forward: bool = False) -> np.ndarray:
    """(T, J, 3) -> quaternions (T, J, 4): entry 0 is the root's heading rotation (identity at
    frame 0), entry j the rotation of bone parent->j relative to the previous bone of its chain
    (the first bone of a chain is relative to the root). Rest pose: `skel.raw_offsets`."""
    T = len(joints)
    root = qbetween(_ik_forward(joints, skel, smooth_forward), FORWARD)  # (T, 4)
    root[0] = (1.0, 0.0, 0.0, 0.0)
    quats = np.zeros((T, skel.n_joints, 4))
    quats[:, 0] = root
    for chain in skel.kinematic_chain:
        R = root  # (T, 4) global rotation of the previous bone
        for parent, child in zip(chain[:-1], chain[1:]):
            bone = joints[:, child] - joints[:, parent]  # (T, 3)
            R_global = qbetween(skel.raw_offsets[child], bone)
            quats[:, child] = qmul(qinv(R), R_global)
            R = R_global
    return quats


def forward_kinematics(quats: np.ndarray, root_pos: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """quaternions (T, J, 4) as `inverse_kinematics` gives them, root positions (T, 3) ->
    joints (T, J, 3) with the bone lengths of `skel`."""
    offsets = skel.offsets  # (J, 3)
    joints = np.zeros(quats.shape[:-1] + (3,))
    joints[:, 0] = root_pos
    for chain in skel.kinematic_chain:
        R = quats[:, 0]
        for parent, child in zip(chain[:-1], chain[1:]):
            R = qmul(R, quats[:, child])
            joints[:, child] = qrot(R, np.broadcast_to(offsets[child], root_pos.shape)) + joints[:, parent]
    return joints


def uniform_skeleton(joints: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """(T, J, 3) -> (T, J, 3): the same bone directions with the target bone lengths; the root
    trajectory is scaled by target / source length of the two `leg_joints` bones (frame 0)."""
    a, b = skel.leg_joints
    src = sum(np.linalg.norm(joints[0, j] - joints[0, skel.parents[j]]) for j in (a, b))
    scale = (skel.bone_lengths[a] + skel.bone_lengths[b]) / src
    return forward_kinematics(inverse_kinematics(joints, skel), joints[:, 0] * scale, skel)


def canonicalize(joints, skel: Skeleton = T2M) -> np.ndarray:
    """(T, J, 3) -> (T, J, 3) float64: steps 1-3 of `extract_features` (uniform skeleton, on the
    floor, root xz of frame 0 at the origin, frame 0 facing +z). `recover_joints(
    extract_features(j))` reproduces `canonicalize(j)[:-1]`."""
    pos = uniform_skeleton(_check_joints(joints, skel), skel)
    pos[..., 1] -= pos[..., 1].min()
    pos -= pos[0, 0] * np.array([1.0, 0.0, 1.0])
    turn = qbetween(facing(pos[0], skel), FORWARD)  # (4,)
    return qrot(turn, pos)


def foot_contacts(pos: np.ndarray, skel: Skeleton = T2M) -> np.ndarray:
    """(T, J, 3) -> (T-1, 4) float: 1 where the squared displacement of a foot joint to the next
    frame is below `skel.contact_threshold` (order: feet_left then feet_right). HumanML3D also
    defines height limits (3.0, 2.0) but never applies them; neither do we."""
    feet = list(skel.feet_left) + list(skel.feet_right)
    step2 = ((pos[1:, feet] - pos[:-1, feet]) ** 2).sum(-1)  # (T-1, 4)
    return (step2 < skel.contact_threshold).astype(np.float64)


def extract_features(joints, skel: Skeleton = T2M) -> np.ndarray:
    """joints (T, J, 3), y up, any units consistent with `skel` -> features (T-1, D) float32.

    One deliberate difference from HumanML3D: the frame-to-frame root rotation is taken with
    w >= 0 before its angle is read, so a heading that passes through 180 degrees (turning
    around, circles) keeps the right sign. HumanML3D reads arcsin of the raw product, whose
    sign flips there and breaks `recover_joints`; without such a crossing both are identical."""
    pos = canonicalize(joints, skel)  # (T, J, 3)
    contacts = foot_contacts(pos, skel)  # (T-1, 4)

    quats = inverse_kinematics(pos, skel, smooth_forward=True)  # (T, J, 4)
    r_rot = quats[:, 0]  # (T, 4)
    r_step = qmul(r_rot[1:], qinv(r_rot[:-1]))  # (T-1, 4)
    r_step *= np.where(r_step[:, :1] < 0, -1.0, 1.0)
    root_rot_velocity = np.arcsin(np.clip(r_step[:, 2:3], -1.0, 1.0))  # (T-1, 1)
    root_linear_velocity = qrot(r_rot[1:], pos[1:, 0] - pos[:-1, 0])[:, [0, 2]]  # (T-1, 2)

    ric = pos - pos[:, :1] * np.array([1.0, 0.0, 1.0])  # (T, J, 3)
    ric = qrot(r_rot[:, None], ric)
    root_height = ric[:-1, 0, 1:2]  # (T-1, 1)

    rot6d = quat_to_cont6d(quats[:, 1:])  # (T, J-1, 6)
    local_velocity = qrot(r_rot[:-1, None], pos[1:] - pos[:-1])  # (T-1, J, 3)

    n = len(pos) - 1
    out = np.concatenate([root_rot_velocity, root_linear_velocity, root_height,
                          ric[:-1, 1:].reshape(n, -1), rot6d[:-1].reshape(n, -1),
                          local_velocity.reshape(n, -1), contacts], axis=-1)
    return out.astype(np.float32)


def recover_root(features, skel: Skeleton = T2M) -> tuple[np.ndarray, np.ndarray]:
    """features (T, D) -> (r_rot (T, 4) heading quaternions, r_pos (T, 3) root positions):
    integrate the root's angular and linear velocities from the origin, facing +z."""
    f = _check_features(features, skel)
    half_angle = np.concatenate([[0.0], np.cumsum(f[:-1, 0])])  # (T,)
    r_rot = yrot_quat(half_angle)  # (T, 4)
    step = np.zeros((len(f), 3))
    step[1:, [0, 2]] = f[:-1, 1:3]
    r_pos = np.cumsum(qrot(qinv(r_rot), step), axis=0)  # (T, 3)
    r_pos[:, 1] = f[:, 3]
    return r_rot, r_pos


def recover_joints(features, skel: Skeleton = T2M) -> np.ndarray:
    """features (T, D) -> joints (T, J, 3) float32 from root velocities + ric positions."""
    f = _check_features(features, skel)
    r_rot, r_pos = recover_root(f, skel)
    ric = f[:, skel.layout["ric"]].reshape(len(f), skel.n_joints - 1, 3)  # (T, J-1, 3)
    joints = qrot(qinv(r_rot)[:, None], ric)
    joints[..., [0, 2]] += r_pos[:, None, [0, 2]]
    return np.concatenate([r_pos[:, None], joints], axis=1).astype(np.float32)


def grounded_mask(joints, features, skel: Skeleton = T2M) -> np.ndarray:
    """joints (T, J, 3), features (T, D) -> (T, 4) bool: foot joint i (feet_left then feet_right) is
    down in frame t when its contact channel exceeds `skel.ground_contact` and it is within
    `skel.ground_gate` of the clip's floor (the `skel.ground_quantile` quantile of the lowest foot
    joint's height per frame)."""
    h = np.asarray(joints, np.float64)[:, list(skel.feet_left) + list(skel.feet_right), 1]  # (T, 4)
    floor = np.quantile(h.min(axis=1), skel.ground_quantile)
    return (np.asarray(features)[:, skel.layout["foot_contact"]] > skel.ground_contact) & (h <= floor + skel.ground_gate)


def ground_feet(joints, features, skel: Skeleton = T2M) -> np.ndarray:
    """joints (T, J, 3) recovered from `features` (T, D) -> the same joints, each frame shifted in y
    so that its lowest grounded foot joint stands at y = 0. A foot joint is grounded in a frame when
    its contact channel exceeds `skel.ground_contact` and it is within `skel.ground_gate` of the
    clip's floor (the `skel.ground_quantile` quantile of the lowest foot joint's height per frame).
    Frames without a grounded foot get the shift interpolated linearly between their neighbours
    (held at the ends); no grounded frame at all leaves the joints as they are.

    Why: a decoded motion's foot heights carry 1-3 cm of jitter (within the VQ's error in
    normalised units), so a walk's feet seem to leave the floor; the contact channels say when
    they should not. The gate is there because HumanML3D's contacts are velocity-only: at a jump's
    apex the still feet read "in contact", and ungated they would pull the jump down."""
    f = _check_features(features, skel)
    j = np.asarray(joints, dtype=np.float64)  # (T, J, 3)
    if j.shape != (len(f), skel.n_joints, 3):
        raise ValueError(f"ground_feet: joints {j.shape} do not match features {f.shape}")
    if len(f) == 0:
        return j.astype(np.float32)
    feet = list(skel.feet_left) + list(skel.feet_right)
    h = j[:, feet, 1]  # (T, 4), in the order of the contact channels
    lowest = np.where(grounded_mask(j, f, skel), h, np.inf).min(axis=1)  # (T,)
    frames = np.flatnonzero(np.isfinite(lowest))
    if len(frames):
        j[..., 1] -= np.interp(np.arange(len(f)), frames, lowest[frames])[:, None]
    return j.astype(np.float32)


def motion_joints(features, skel: Skeleton = T2M) -> np.ndarray:
    """Decoded features (T, D) -> the joints (T, J, 3) float32 a generated motion is shown, written
    and judged by (web/src/recovery.ts does the same, bit for bit): `recover_joints`, smoothed in
    time, made rigid (`rigid.rigid_joints`), `ground_feet`, then the feet locked where they are
    down (`rigid.lock_feet`). A skeleton without a rig (KIT) gets `recover_joints` + `ground_feet`."""
    from .rigid import lock_feet, rig_for, rigid_joints, smooth

    raw = recover_joints(features, skel)
    rig = rig_for(skel)
    if rig is None or len(raw) == 0:
        return ground_feet(raw, features, skel)
    body = rigid_joints(smooth(raw, rig.smoothing), rig, skel.parents)
    return lock_feet(ground_feet(body, features, skel), features, rig, skel).astype(np.float32)


FEAT_BIAS = 5.0  # HumanML3D: the root and foot-contact groups weigh 5x after normalisation


def normalisation_stats(s1, s2, count: int, skel: Skeleton = T2M) -> tuple[np.ndarray, np.ndarray]:
    """Running sums over training frames (s1 = sum x, s2 = sum x^2, (D,) float64) -> (Mean, Std)
    float32, as HumanML3D's `cal_mean_variance` makes the released Mean.npy / Std.npy:
    Mean per dim; Std averaged within each feature group (root rotation velocity, root linear
    velocity, root height, ric, rot6d, local velocity, foot contacts), the root and contact
    groups divided by FEAT_BIAS. One Std per group keeps near-constant dims (a 6D rotation
    entry that hardly moves) from being blown up to unit variance, so the loss weighs a joint
    by how far it really moves."""
    mean = s1 / count
    std = np.sqrt(np.maximum(s2 / count - mean ** 2, 0.0))
    out = np.empty(skel.feature_dim)
    for group, sl in skel.layout.items():
        biased = group.startswith("root_") or group == "foot_contact"
        out[sl] = std[sl].mean() / (FEAT_BIAS if biased else 1.0)
    if not np.all(out > 0):
        raise ValueError(f"normalisation: a feature group has zero variance over {count} frames (std {out.min()})")
    return mean.astype(np.float32), out.astype(np.float32)
