import pytest
import torch

from attt2m.models.bpst import BPST, body_part_mask, body_parts, token_layout
from model_helpers import skeleton

torch.set_num_threads(1)


@pytest.mark.parametrize("name,J,D", [("t2m", 22, 263), ("kit", 21, 251)])
def test_tokens_cover_every_dim_once(name, J, D):
    root, joints, contact = token_layout(J, D)
    flat = root + sum(joints, []) + contact
    assert sorted(flat) == list(range(D))
    assert len(root) == 7 and len(joints) == J - 1 and all(len(j) == 12 for j in joints) and len(contact) == 4


def test_t2m_token_content():
    root, joints, contact = token_layout(22, 263)
    assert root == [0, 1, 2, 3, 193, 194, 195]
    assert joints[0] == [4, 5, 6] + list(range(67, 73)) + [196, 197, 198]       # joint 1 (left hip)
    assert joints[20][-3:] == [256, 257, 258]                                     # joint 21 velocity
    assert contact == [259, 260, 261, 262]


def test_bad_feature_dim():
    with pytest.raises(ValueError, match="feature_dim 260"):
        token_layout(22, 260)


def test_mask_follows_body_parts():
    skel = skeleton("t2m")
    parts = body_parts(skel)
    M = body_part_mask(parts, 23)
    ok = lambda i, j: M[i, j] == 0                                                # noqa: E731
    assert ok(20, 18) and ok(18, 16) and ok(20, 9)          # left arm chain, spine3 joins the arms
    assert not ok(20, 21) and not ok(20, 10) and not ok(20, 0)  # left wrist vs right wrist / left foot / root
    assert ok(22, 10) and ok(22, 11) and ok(22, 0)          # contact with both legs (and root)
    assert not ok(22, 20) and not ok(22, 15)                # contact not with arms / head
    assert (M == M.t()).all()


def test_kit_contact_on_legs():
    skel = skeleton("kit")
    parts = body_parts(skel)
    with_contact = [p for p in parts if 21 in p]
    assert len(with_contact) == 2 and all({14, 19} & set(p) for p in with_contact)


def test_one_layer_attention_stays_inside_parts():
    torch.manual_seed(0)
    skel = skeleton("t2m")
    net = BPST(skel, width=16, n_layer=1, n_head=2, ffn=32, dropout=0.0).eval()
    root, joints, contact = token_layout(22, 263)
    x = torch.randn(1, 3, 263)
    y = net(x).view(1, 3, 23, 16)
    x2 = x.clone()
    x2[..., joints[20 - 1]] += 3.0                          # perturb the left wrist token
    y2 = net(x2).view(1, 3, 23, 16)
    changed = (y2 - y).abs().amax(dim=(0, 1, 3)) > 1e-6     # (23,) tokens whose output moved
    left_arm = {9, 13, 16, 18, 20}
    assert set(changed.nonzero().flatten().tolist()) == left_arm
