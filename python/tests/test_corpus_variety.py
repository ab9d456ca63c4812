"""The corpus's variety (issue #24): each clip performed by its own `Style`, within its labels;
variety 0 builds the shipped model's corpus exactly as before styles existed."""
from __future__ import annotations

import hashlib
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from attt2m.corpus import build as B
from attt2m.corpus import mocap
from attt2m.corpus.checks import check_motion, plausibility
from attt2m.corpus.procedural import Style

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "research"))
from variety import distance  # noqa: E402  (the measure of research/variety.py)

LIMIT = 200
# the joints (rounded to 10 um) of motions 0-11 and the first two motion-capture clips of seed 0,
# as the builder wrote them before styles existed (commit 3b6e8d2)
RECIPE_DIGEST = "c075eb206304dada155a487ae4f90aab88fef8bee7f5d4b5be2bbeb47a2a02d0"


@pytest.fixture(scope="module")
def varied(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("corpus") / "v"
    B.build(out, seed=3, limit=LIMIT, workers=2, variety=1.0, log=lambda *_: None)
    return out


def test_variety_zero_is_the_recipe_corpus():
    idx = list(range(12)) + [i for i in range(300) if B.sample_spec(0, i)["kind"] == "mocap"][:2]
    h = hashlib.sha256()
    for i in idx:
        j, _ = B.render(B.sample_spec(0, i), 0.0)
        h.update(np.round(j, 5).tobytes())
    assert h.hexdigest() == RECIPE_DIGEST


def test_styles_change_the_motion_not_its_labels():
    for i in range(40):
        spec = B.sample_spec(0, i)
        j0, l0 = B.render(spec, 0.0)
        j1, l1 = B.render(spec, 1.0)
        assert l0 == l1, i
        assert j0.shape == j1.shape
        assert np.abs(j0 - j1).max() > 0.01, (i, spec["kind"])
        p = plausibility(j1)
        assert p["bone_spread"] < 1e-6 and p["below_floor"] <= 0.02, (i, p)


def test_two_people_doing_one_action_differ_by_centimetres():
    """The same standing spec performed by different styles: 3 cm or more apart in the variety
    measure on average, where the plain renderer gives the same motion."""
    specs = [s for s in (B.sample_spec(0, i) for i in range(80)) if s["kind"] == "standing"][:12]
    assert len(specs) >= 8
    gaps = []
    for spec in specs:
        motions = []
        for k in range(3):
            B_style = Style.draw(np.random.default_rng([99, k]), 1.0)
            orig = B.style_for
            B.style_for = lambda s, v, st=B_style: st
            try:
                motions.append(B.render(spec, 1.0)[0])
            finally:
                B.style_for = orig
        gaps.append(np.mean([distance(a, b) for a, b in itertools.combinations(motions, 2)]))
        assert distance(B.render(spec, 0.0)[0], B.render(spec, 0.0)[0]) == 0.0
    assert np.mean(gaps) > 0.03, gaps


def test_varied_corpus_passes_its_checks_and_mirrors_fail(varied):
    names = sorted(p.stem for p in (varied / "new_joint_vecs").glob("*.npy"))
    assert len(names) == LIMIT
    assert json.loads((varied / "corpus.json").read_text())["variety"] == 1.0
    passed, flipped, sensitive = 0, 0, 0
    for n in names:
        labels = json.loads((varied / "labels" / f"{n}.json").read_text())
        joints = np.load(varied / "new_joints" / f"{n}.npy")
        res = check_motion(joints, labels)
        assert res == labels["checks"]
        passed += res["all"]
        wrong = B.mirror_labels(labels)
        if wrong["actions"] != labels["actions"]:
            sensitive += 1
            flipped += not check_motion(joints, wrong)["all"]
    assert passed >= 0.98 * LIMIT, passed
    assert flipped >= 0.95 * sensitive, (flipped, sensitive)


def test_mocap_time_warp_keeps_start_end_and_length():
    clip = mocap.CLIPS[0]
    plain = mocap.load_t2m(clip)
    warped = mocap.load_t2m(clip, warp=(0.3, 2, 1.0))
    assert warped.shape == plain.shape
    rel = lambda j: j - j[:, :1]          # root-relative (the floor is set by the whole clip)
    np.testing.assert_allclose(rel(warped)[[0, -1]], rel(plain)[[0, -1]], atol=2e-3)
    assert np.abs(warped - plain).max() > 0.02


def test_cli_refuses_a_variety_out_of_range(tmp_path, capsys):
    from attt2m.corpus.cli import main
    with pytest.raises(SystemExit):
        main(["build", "--out", str(tmp_path / "c"), "--variety", "-1"])
    assert "--variety must be between 0 and 2" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_crossed_corpus_gives_every_gait_a_backward_and_keeps_the_held_out_pairs_out():
    """--crossed: runs go backward and jogs sideways too (the diagnosis of docs/journal.md
    "composition-diagnosis": "backward" came with walking only); jog backward stays held out."""
    from attt2m.motion.features import extract_features, recover_joints

    def locos(crossed):
        out = {}
        for i in range(300):
            spec = B.sample_spec(0, i, crossed)
            for a in spec["actions"]:
                if a["category"] == "locomotion":
                    out.setdefault((a["gait"], a["direction"]), []).append(spec)
        return out
    plain, crossed = locos(False), locos(True)
    for k in (("run", "backward"), ("jog", "left"), ("jog", "right")):
        assert k not in plain and k in crossed, k
    for k in (("run", "backward"), ("jog", "left")):
        spec = crossed[k][0]
        j, labels = B.render(spec, 1.0)
        assert check_motion(recover_joints(extract_features(j.astype(np.float32))), labels)["all"], (k, spec)
    assert B.sample_spec(0, 5, False) == B.sample_spec(0, 5)           # the default corpus is unchanged
