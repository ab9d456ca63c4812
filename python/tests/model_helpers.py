"""Shared helpers of the model tests: skeleton facts (attt2m.skeleton when present, else the
t2m / KIT facts of docs/contract.md written out here) and tiny configs."""
from __future__ import annotations

from types import SimpleNamespace

T2M_CHAIN = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15], [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]]
KIT_CHAIN = [[0, 11, 12, 13, 14, 15], [0, 16, 17, 18, 19, 20], [0, 1, 2, 3, 4], [3, 5, 6, 7], [3, 8, 9, 10]]


def skeleton(name: str):
    try:
        from attt2m.skeleton import get_skeleton
    except ImportError:
        if name == "t2m":
            return SimpleNamespace(name="t2m", n_joints=22, feature_dim=263, kinematic_chain=T2M_CHAIN,
                                   feet_left=[7, 10], feet_right=[8, 11], fps=20)
        return SimpleNamespace(name="kit", n_joints=21, feature_dim=251, kinematic_chain=KIT_CHAIN,
                               feet_left=[19, 20], feet_right=[14, 15], fps=12.5)
    return get_skeleton(name)


_ENCODER = None


def text_encoder():
    """One MiniLM per test session (loading costs 1-2 s)."""
    global _ENCODER
    if _ENCODER is None:
        from attt2m.text import TextEncoder

        _ENCODER = TextEncoder()
    return _ENCODER
