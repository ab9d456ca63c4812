"""research/speculative.py: the Jacobi + prompt-lookup draft, and that speculative sampling gives
the sequential sampler's codes on the shipped model."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "research"))
from speculative import draft, speculative  # noqa: E402

END = 9


def test_draft_prefers_the_last_runs_guesses_then_looks_up_the_codes():
    assert draft([1, 2, 3, 1, 2], {}, 3, END) == [3, 1, 2]            # after "1 2" came 3, then "2 3" -> 1 ...
    assert draft([1, 2, 3, 1, 2], {5: 7}, 2, END) == [7, 7]          # guess for code 5; "2 7" unseen, "7" -> last code
    assert draft([4], {}, 2, END) == [4, 4]                          # nothing to look up: the last code
    assert draft([], {}, 2, END) == [0, 0]
    assert draft([1, 2], {2: 5, 3: END, 4: 6}, 3, END) == [5]        # stops before a guess of end


@pytest.mark.parametrize("T", [2, 4, 8])
def test_speculative_sampling_gives_the_sequential_codes(T):
    from attt2m.runtime.onnx_backend import OnnxBackend

    be = OnnxBackend(threads=1)
    s = {k: be.sampling[k] for k in ("temperature", "top_k", "min_codes")}
    for prompt in ("a person jumps up and down", "someone waves with both hands"):
        text = be.text(prompt)
        for seed in (0, 5):
            codes, runs = speculative(be, text, seed, T, s)
            ref = be.sample(text, seed)[0]
            assert codes == ref
            assert runs <= len(ref) + 1
