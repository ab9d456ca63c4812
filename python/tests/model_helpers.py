"""Shared helpers of the model tests."""
from __future__ import annotations

from attt2m.motion.skeleton import get_skeleton

_ENCODER = None


def skeleton(name: str):
    return get_skeleton(name)


def text_encoder():
    """One MiniLM per test session (loading costs 1-2 s)."""
    global _ENCODER
    if _ENCODER is None:
        from attt2m.data.text import TextEncoder

        _ENCODER = TextEncoder()
    return _ENCODER
