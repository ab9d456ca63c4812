"""Shared test setup: one torch thread (the machine is shared), and the read-only reference
data under <repo>/../shared/reference (skips with a reason where it is absent)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

if importlib.util.find_spec("torch") is not None:
    import torch

    torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[2]
REFERENCE = REPO.parent / "shared" / "reference"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """<repo>/../shared/reference: t2m_skeleton.json and two real HumanML3D clips."""
    if not (REFERENCE / "t2m_skeleton.json").is_file():
        pytest.skip(f"reference data absent: {REFERENCE} (needs ../shared/reference next to the repo)")
    return REFERENCE


@pytest.fixture(scope="session")
def humanml3d_dir(reference_dir: Path) -> Path:
    """The two real clips in the released HumanML3D layout."""
    d = reference_dir / "humanml3d"
    if not (d / "new_joint_vecs" / "000000.npy").is_file():
        pytest.skip(f"real HumanML3D clips absent: {d}")
    return d
