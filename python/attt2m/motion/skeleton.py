"""Skeleton facts of the two HumanML3D-style datasets, as code.

t2m  (HumanML3D): 22 SMPL joints, 263-dim features, 20 fps, metres, y up, faces +z at frame 0.
KIT  (KIT-ML):    21 MMM joints, 251-dim features, 12.5 fps.

Feature layout of a skeleton with J joints (HumanML3D's `new_joint_vecs`):
    root_rot_velocity  1            y-rotation between frames (rad, HumanML3D's half-angle)
    root_linear_velocity 2          root xz velocity in the root's own frame
    root_height        1            root y
    ric          3 (J-1)            joint positions relative to the root, heading removed
    rot6d        6 (J-1)            local joint rotations (first two matrix columns)
    local_velocity 3 J              joint velocities in the root's frame
    foot_contact       4            left heel, left toe, right heel, right toe (0/1)
t2m: 4 + 63 + 126 + 66 + 4 = 263;  KIT: 4 + 60 + 120 + 63 + 4 = 251.

BPST tokens per frame (paper Sec. 3.1): token 0 = root, tokens 1..J-1 = joints,
token J = foot-contact token. `body_parts` partitions them into the paper's five parts; the
contact token belongs to both LEG parts (the paper adds it against foot sliding), not to the
arms as in the authors' HumanML3D code.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BODY_PARTS = ("torso", "left_arm", "right_arm", "left_leg", "right_leg")


@dataclass(frozen=True, eq=False)
class Skeleton:
    name: str
    fps: float
    joint_names: tuple[str, ...]
    kinematic_chain: tuple[tuple[int, ...], ...]  # chains from a root joint outwards
    raw_offsets: np.ndarray  # (J, 3) unit rest direction of the bone parent -> joint
    bone_lengths: np.ndarray  # (J,) target length of the bone parent -> joint (0 for the root)
    feet_left: tuple[int, int]  # (heel/ankle, toe) joints whose contacts fill feature slots 0, 1
    feet_right: tuple[int, int]  # ... slots 2, 3
    face_joints: tuple[int, int, int, int]  # (r_hip, l_hip, r_shoulder, l_shoulder), HumanML3D order
    leg_joints: tuple[int, int]  # the two bones whose summed length sets the retarget scale
    body_parts: dict[str, tuple[int, ...]]  # part -> token indices (0 root, 1..J-1, J contact)
    contact_threshold: float = 0.002  # squared per-frame foot displacement below which = contact
    ground_contact: float = 0.5  # `features.ground_feet`: a decoded contact channel above this = foot down
    ground_gate: float = 0.05  # ... and counts only within this of the floor (m)
    ground_quantile: float = 0.05  # ... the floor: this quantile of the lowest foot height per frame
    max_frames: int = 196
    min_frames: int = 40  # T2M's length filter: keep min_frames <= T (< 200 in T2M; see data)
    parents: tuple[int, ...] = field(init=False)
    layout: dict[str, slice] = field(init=False)

    def __post_init__(self):
        J = len(self.joint_names)
        parents = [-1] * J
        for chain in self.kinematic_chain:
            for a, b in zip(chain[:-1], chain[1:]):
                parents[b] = a
        object.__setattr__(self, "parents", tuple(parents))
        sizes = [("root_rot_velocity", 1), ("root_linear_velocity", 2), ("root_height", 1),
                 ("ric", 3 * (J - 1)), ("rot6d", 6 * (J - 1)), ("local_velocity", 3 * J),
                 ("foot_contact", 4)]
        layout, start = {}, 0
        for key, n in sizes:
            layout[key] = slice(start, start + n)
            start += n
        object.__setattr__(self, "layout", layout)
        assert self.raw_offsets.shape == (J, 3) and self.bone_lengths.shape == (J,)
        tokens = set().union(*self.body_parts.values())
        assert tuple(self.body_parts) == BODY_PARTS and tokens == set(range(J + 1)), self.name

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def feature_dim(self) -> int:
        return self.layout["foot_contact"].stop

    @property
    def n_tokens(self) -> int:
        """Tokens per frame for the BPST encoder: root + (J-1) joints + foot contact."""
        return self.n_joints + 1

    @property
    def offsets(self) -> np.ndarray:
        """(J, 3) target bone vectors in the rest pose: raw direction x target length."""
        return self.raw_offsets * self.bone_lengths[:, None]

    def to_dict(self) -> dict:
        """The JSON-able facts the manifest carries (see docs/contract.md)."""
        return {"name": self.name, "fps": float(self.fps), "n_joints": int(self.n_joints),
                "feature_dim": int(self.feature_dim), "joint_names": list(self.joint_names),
                "parents": [int(p) for p in self.parents],
                "kinematic_chain": [[int(j) for j in c] for c in self.kinematic_chain],
                "feet_left": [int(j) for j in self.feet_left], "feet_right": [int(j) for j in self.feet_right],
                "grounding": self.grounding(), "rig": self.rig()}

    def rig(self) -> dict | None:
        """`rigid.rig_for(self)` as the manifest carries it (None: no rig)."""
        from .rigid import rig_for

        r = rig_for(self)
        return None if r is None else r.to_dict()

    def grounding(self) -> dict:
        """`features.ground_feet`'s parameters as the manifest carries them (docs/contract.md)."""
        return {"contact_dims": list(range(self.layout["foot_contact"].start, self.layout["foot_contact"].stop)),
                "foot_joints": list(self.feet_left) + list(self.feet_right),
                "contact_threshold": float(self.ground_contact), "gate": float(self.ground_gate),
                "floor_quantile": float(self.ground_quantile)}


T2M = Skeleton(
    name="t2m",
    fps=20.0,
    joint_names=("pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
                 "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
                 "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
                 "left_elbow", "right_elbow", "left_wrist", "right_wrist"),
    kinematic_chain=((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15),
                     (9, 14, 17, 19, 21), (9, 13, 16, 18, 20)),
    raw_offsets=np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0],
                          [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1],
                          [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, -1, 0], [0, -1, 0],
                          [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0]], dtype=np.float64),
    # The uniform target skeleton of HumanML3D (its clip 000021): measured on the released
    # new_joints, where every clip has exactly these lengths (std < 3e-7 m over all frames).
    bone_lengths=np.array([0.0, 0.103074, 0.1098834, 0.1315682, 0.3936232, 0.3901882, 0.1431902,
                           0.432433, 0.4256434, 0.0573647, 0.1433818, 0.1494191, 0.2193601,
                           0.1374868, 0.1433828, 0.1030392, 0.131614, 0.1229844, 0.2568399,
                           0.2630919, 0.2660118, 0.2698763]),
    feet_left=(7, 10),
    feet_right=(8, 11),
    face_joints=(2, 1, 17, 16),
    leg_joints=(5, 8),
    body_parts={
        "torso": (0, 3, 6, 9, 12, 15),
        "left_arm": (9, 13, 16, 18, 20),
        "right_arm": (9, 14, 17, 19, 21),
        "left_leg": (0, 1, 4, 7, 10, 22),
        "right_leg": (0, 2, 5, 8, 11, 22),
    },
)

# KIT-ML (MMM model). Chain, raw offsets, feet and facing joints are HumanML3D's KIT facts.
# Beware: HumanML3D's KIT scripts call 11/16 (hips), 5/8 (shoulders), 14-15/19-20 (feet)
# right/left, while the MMM joint names (LH = 11, LS = 5, LF = 15 ...) say the opposite. The
# features are defined by the indices, so `face_joints`, `feet_left`, `feet_right` keep
# HumanML3D's assignment (the released KIT features' contact slots 0-1 are joints 19-20), and
# the names and `body_parts` follow the MMM names.
# Bone lengths: HumanML3D takes them from KIT clip 03950, which is not available here; these
# are adult MMM proportions in metres (1.75 m body). Real KIT-ML joints are stored in
# millimetres, so features extracted here from real KIT joints are not the released ones;
# `recover_joints` does not depend on bone lengths or units.
KIT = Skeleton(
    name="kit",
    fps=12.5,
    joint_names=("root", "BP", "BT", "BLN", "BUN", "LS", "LE", "LW", "RS", "RE", "RW",
                 "LH", "LK", "LA", "LMrot", "LF", "RH", "RK", "RA", "RMrot", "RF"),
    kinematic_chain=((0, 11, 12, 13, 14, 15), (0, 16, 17, 18, 19, 20), (0, 1, 2, 3, 4),
                     (3, 5, 6, 7), (3, 8, 9, 10)),
    raw_offsets=np.array([[0, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0],
                          [0, -1, 0], [0, -1, 0], [-1, 0, 0], [0, -1, 0], [0, -1, 0], [1, 0, 0],
                          [0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, 1], [-1, 0, 0], [0, -1, 0],
                          [0, -1, 0], [0, 0, 1], [0, 0, 1]], dtype=np.float64),
    bone_lengths=np.array([0.0, 0.10, 0.20, 0.22, 0.14, 0.19, 0.29, 0.25, 0.19, 0.29, 0.25,
                           0.09, 0.42, 0.41, 0.07, 0.08, 0.09, 0.42, 0.41, 0.07, 0.08]),
    feet_left=(19, 20),
    feet_right=(14, 15),
    face_joints=(11, 16, 5, 8),
    leg_joints=(17, 18),
    min_frames=24,  # T2M's KIT minimum
    ground_gate=50.0,  # the released KIT-ML features are in millimetres
    body_parts={
        "torso": (0, 1, 2, 3, 4),
        "left_arm": (3, 5, 6, 7),
        "right_arm": (3, 8, 9, 10),
        "left_leg": (0, 11, 12, 13, 14, 15, 21),
        "right_leg": (0, 16, 17, 18, 19, 20, 21),
    },
)

SKELETONS = {"t2m": T2M, "humanml3d": T2M, "kit": KIT, "kit-ml": KIT}


def get_skeleton(name: str) -> Skeleton:
    """`t2m`/`humanml3d` or `kit`/`kit-ml` (case-insensitive)."""
    try:
        return SKELETONS[name.lower()]
    except KeyError:
        raise ValueError(f"unknown skeleton {name!r}: expected one of {sorted(SKELETONS)}") from None


def skeleton_for_dim(feature_dim: int) -> Skeleton:
    """The skeleton whose feature vector has `feature_dim` entries (263 -> t2m, 251 -> KIT)."""
    for skel in (T2M, KIT):
        if skel.feature_dim == feature_dim:
            return skel
    raise ValueError(f"feature dim {feature_dim} matches no skeleton "
                     f"(t2m has {T2M.feature_dim}, kit has {KIT.feature_dim})")


def skeleton_for_joints(n_joints: int) -> Skeleton:
    """The skeleton with `n_joints` joints (22 -> t2m, 21 -> KIT)."""
    for skel in (T2M, KIT):
        if skel.n_joints == n_joints:
            return skel
    raise ValueError(f"{n_joints} joints matches no skeleton (t2m has 22, kit has 21)")
