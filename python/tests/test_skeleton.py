"""The skeleton facts in code agree with the reference json and with themselves."""
import json

import numpy as np
import pytest

from attt2m.motion.skeleton import BODY_PARTS, KIT, T2M, get_skeleton, skeleton_for_dim, skeleton_for_joints


def test_t2m_matches_reference_json(reference_dir):
    ref = json.loads((reference_dir / "t2m_skeleton.json").read_text())
    assert T2M.fps == ref["fps"] and T2M.max_frames == ref["max_frames"]
    assert list(T2M.joint_names) == ref["joint_names"]
    assert list(T2M.parents) == ref["parents"]
    assert [list(c) for c in T2M.kinematic_chain] == ref["kinematic_chain"]
    np.testing.assert_array_equal(T2M.raw_offsets, ref["raw_offset_directions"])
    # the json rounds to 0.1 mm; the code carries the measured lengths to 0.1 um
    for j, length in ref["bone_lengths_m"].items():
        assert T2M.bone_lengths[int(j)] == pytest.approx(length, abs=5.1e-5)
    assert list(T2M.feet_left) == ref["feet"]["left"] and list(T2M.feet_right) == ref["feet"]["right"]
    fj = ref["face_joints"]
    assert T2M.face_joints == (fj["r_hip"], fj["l_hip"], fj["r_shoulder"], fj["l_shoulder"])
    assert T2M.contact_threshold == ref["foot_contact_velocity_threshold"]
    for key, name in [("root_angular_velocity_y", "root_rot_velocity"),
                      ("root_linear_velocity_xz", "root_linear_velocity"), ("root_height_y", "root_height"),
                      ("ric_positions_joints_1_to_21", "ric"), ("rot6d_joints_1_to_21", "rot6d"),
                      ("local_velocities_joints_0_to_21", "local_velocity"),
                      ("foot_contacts_l_heel_l_toe_r_heel_r_toe", "foot_contact")]:
        start, stop = ref["feature_263_layout"][key]
        assert T2M.layout[name] == slice(start, stop), name
    assert list(BODY_PARTS) == ref["body_parts_paper"]


def test_t2m_bone_lengths_match_real_clips(humanml3d_dir):
    for name in ("000000", "012314"):
        j = np.load(humanml3d_dir / "new_joints" / f"{name}.npy").astype(np.float64)
        lengths = np.linalg.norm(j[:, 1:] - j[:, list(T2M.parents[1:])], axis=-1)  # (T, 21)
        # the clips went through float32 rotations: per-frame lengths scatter by ~1e-6 m
        np.testing.assert_allclose(lengths, np.broadcast_to(T2M.bone_lengths[1:], lengths.shape), atol=3e-6)
        np.testing.assert_allclose(lengths.mean(0), T2M.bone_lengths[1:], atol=2e-7)


def test_kit_matches_reference_json(reference_dir):
    ref = json.loads((reference_dir / "t2m_skeleton.json").read_text())["kit"]
    assert KIT.fps == ref["fps"] and KIT.n_joints == ref["joints"] and KIT.feature_dim == ref["feature_dim"]
    assert [list(c) for c in KIT.kinematic_chain] == ref["kinematic_chain"]
    assert list(KIT.feet_left) == ref["feet"]["left"] and list(KIT.feet_right) == ref["feet"]["right"]
    fj = ref["face_joints"]
    assert KIT.face_joints == (fj["r_hip"], fj["l_hip"], fj["r_shoulder"], fj["l_shoulder"])


@pytest.mark.parametrize("skel,dim,parts", [(T2M, 263, 23), (KIT, 251, 22)])
def test_layout_and_dims(skel, dim, parts):
    J = skel.n_joints
    assert skel.feature_dim == dim == 4 + (J - 1) * 3 + (J - 1) * 6 + J * 3 + 4
    spans = list(skel.layout.values())
    assert spans[0].start == 0 and all(a.stop == b.start for a, b in zip(spans[:-1], spans[1:]))
    assert skel.n_tokens == parts
    # parents come from the chains; every joint but the root has one; raw offsets are unit axes
    assert skel.parents[0] == -1 and all(0 <= p < J for p in skel.parents[1:])
    np.testing.assert_array_equal(np.abs(skel.raw_offsets[1:]).sum(1), 1)
    assert (skel.bone_lengths[1:] > 0).all() and skel.bone_lengths[0] == 0


@pytest.mark.parametrize("skel", [T2M, KIT])
def test_body_parts_follow_the_paper(skel):
    contact = skel.n_joints  # the foot-contact token
    assert tuple(skel.body_parts) == ("torso", "left_arm", "right_arm", "left_leg", "right_leg")
    covered = set().union(*skel.body_parts.values())
    assert covered == set(range(skel.n_tokens))
    # the contact token belongs to the legs (paper), not to the arms (reference code)
    holders = {p for p, toks in skel.body_parts.items() if contact in toks}
    assert holders == {"left_leg", "right_leg"}
    # each part is a connected piece of the tree (every joint's parent is in the part or is root)
    for part, toks in skel.body_parts.items():
        joints = [t for t in toks if t != contact]
        for t in joints[1:]:
            assert skel.parents[t] in joints, (skel.name, part, t)


def test_t2m_parts_by_name():
    names = T2M.joint_names
    for side in ("left", "right"):
        arm = {names[t] for t in T2M.body_parts[f"{side}_arm"]}
        leg = {names[t] for t in T2M.body_parts[f"{side}_leg"] if t < 22}
        assert {f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"} <= arm
        assert {f"{side}_hip", f"{side}_knee", f"{side}_ankle", f"{side}_foot"} <= leg


def test_lookups_and_errors():
    assert get_skeleton("T2M") is T2M and get_skeleton("kit-ml") is KIT
    assert skeleton_for_dim(263) is T2M and skeleton_for_dim(251) is KIT
    assert skeleton_for_joints(22) is T2M and skeleton_for_joints(21) is KIT
    with pytest.raises(ValueError, match="262"):
        skeleton_for_dim(262)
    with pytest.raises(ValueError, match="smpl"):
        get_skeleton("smpl")
    d = T2M.to_dict()
    json.dumps(d)
    assert d["feature_dim"] == 263 and d["parents"][:3] == [-1, 0, 0]
