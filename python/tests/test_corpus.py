"""The built-in corpus: layout, determinism, physical plausibility, captions, splits, and the
caption-consistency checks (they pass on the corpus's own motions and fail for wrong labels)."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from attt2m.corpus import build as B
from attt2m.corpus import captions as C
from attt2m.corpus import rig
from attt2m.corpus.checks import check_motion, plausibility
from attt2m.corpus.procedural import Timeline

LIMIT = 200


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("corpus") / "c"
    B.build(out, seed=3, limit=LIMIT, workers=2, log=lambda *_: None)
    return out


def names_of(root: Path) -> list[str]:
    return sorted(p.stem for p in (root / "new_joint_vecs").glob("*.npy"))


def digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout(corpus):
    names = names_of(corpus)
    assert len(names) == LIMIT
    for d, ext in (("new_joints", ".npy"), ("texts", ".txt"), ("labels", ".json")):
        assert sorted(p.stem for p in (corpus / d).glob("*" + ext)) == names, d
    mean, std = np.load(corpus / "Mean.npy"), np.load(corpus / "Std.npy")
    assert mean.shape == std.shape == (263,) and mean.dtype == std.dtype == np.float32
    assert np.all(std > 0) and np.all(np.isfinite(mean))
    splits = {s: (corpus / f"{s}.txt").read_text().split() for s in ("train", "val", "test", "test_unseen")}
    allnames = sum(splits.values(), [])
    assert sorted(allnames) == names, "every motion is in exactly one split"
    assert all(len(v) > 0 for v in splits.values()), {k: len(v) for k, v in splits.items()}
    which = {n: s for s, ns in splits.items() for n in ns}
    for n in names:   # a motion and its mirror share the split
        m = n[1:] if n.startswith("M") else "M" + n
        if m in which:
            assert which[m] == which[n], n
    # Mean/Std are the training split's statistics
    feats = np.concatenate([np.load(corpus / "new_joint_vecs" / f"{n}.npy") for n in splits["train"]]).astype(np.float64)
    np.testing.assert_allclose(mean, feats.mean(0), rtol=1e-5, atol=1e-6)
    # HumanML3D's Std: one value per feature group (the group's mean std), root and contacts / 5
    cuts, bias = [0, 1, 3, 4, 67, 193, 259, 263], [5, 5, 5, 1, 1, 1, 5]
    for (a, b), k in zip(zip(cuts[:-1], cuts[1:]), bias):
        np.testing.assert_allclose(std[a:b], feats[:, a:b].std(0).mean() / k, rtol=1e-4, atol=1e-7)
    for n in names:
        f = np.load(corpus / "new_joint_vecs" / f"{n}.npy")
        j = np.load(corpus / "new_joints" / f"{n}.npy")
        assert f.dtype == np.float32 and f.shape[1] == 263 and 40 <= len(f) <= 200, (n, f.shape)
        assert j.shape == (len(f), 22, 3)
        lines = (corpus / "texts" / f"{n}.txt").read_text().splitlines()
        labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
        whole = [ln for ln in lines if ln.endswith("#0.0#0.0")]
        assert len(whole) >= 3 and lines[:len(whole)] == whole
        for line in lines:
            cap, toks, start, end = line.split("#")
            assert cap and all("/" in t for t in toks.split()), line
        # a "then" motion also has timed lines: per segment, captions of its action alone (test_continuation.py)
        timed = lines[len(whole):]
        assert len(timed) == (B.SEGMENT_CAPTIONS * 2 if labels["composition"] == "then" else 0), n
        assert ("segments" in labels) == bool(timed)
    lengths = [len(np.load(corpus / "new_joint_vecs" / f"{n}.npy")) for n in names]
    assert np.mean(np.array(lengths) <= 196) > 0.9


def test_layout_reads_as_humanml3d(corpus):
    data = pytest.importorskip("attt2m.data.readers")
    entries = data.load_dataset(corpus, "train")
    whole = [e for e in entries if e.name == e.clip]           # (+ the "then" motions' segments: NAME@a-b)
    assert len(whole) == len((corpus / "train.txt").read_text().split())
    assert entries[0].features.shape[1] == 263 and len(entries[0].captions) >= 3


def test_same_seed_same_bytes(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    B.build(a, seed=5, limit=24, workers=2, log=lambda *_: None)
    B.build(b, seed=5, limit=24, workers=1, log=lambda *_: None)
    B.build(c, seed=6, limit=24, workers=1, log=lambda *_: None)
    assert digest(a) == digest(b)
    assert digest(a) != digest(c)


def test_held_out_combinations_only_in_test_unseen(corpus):
    for s in ("train", "val", "test", "test_unseen"):
        for n in (corpus / f"{s}.txt").read_text().split():
            labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
            assert bool(B.held_out(labels)) == (s == "test_unseen"), (s, n, labels["actions"])


def test_plausible_physics(corpus):
    """Bone lengths constant, nothing below the floor by more than 2 cm, contact feet do not
    slide more than the bound in docs/corpus.md (procedural 5 mm / frame, motion capture 6 cm)."""
    for i in range(LIMIT // 2):
        joints, labels = B.render(B.sample_spec(3, i))
        p = plausibility(joints)
        assert p["bone_spread"] < 1e-6, (i, p)
        assert p["below_floor"] <= 0.02, (i, p)
        assert p["foot_slide"] <= (0.005 if labels["source"] == "procedural" else 0.06), (i, labels["source"], p)
        assert 2.0 <= labels["duration"] <= 10.0
    for n in names_of(corpus):   # the joints recovered from the written features too
        assert np.load(corpus / "new_joints" / f"{n}.npy")[..., 1].min() > -0.02, n


def test_checks_pass_on_corpus_and_fail_on_mirrored_labels(corpus):
    passed, flipped, side_sensitive = 0, 0, 0
    for n in names_of(corpus):
        labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
        joints = np.load(corpus / "new_joints" / f"{n}.npy")
        res = check_motion(joints, labels)
        assert res == labels["checks"]
        passed += res["all"]
        wrong = B.mirror_labels(labels)
        if wrong["actions"] != labels["actions"]:     # a side, direction or turn to swap
            side_sensitive += 1
            flipped += not check_motion(joints, wrong)["all"]
    assert passed >= 0.97 * LIMIT, passed
    assert side_sensitive > LIMIT // 3
    assert flipped >= 0.95 * side_sensitive, (flipped, side_sensitive)


def _standing(n=61, seed=0):
    return Timeline(n, np.random.default_rng(seed))


def test_right_hand_wave_means_right_wrist_moves():
    tl = _standing()
    tl.arm(0.3, 2.7, "right", "wave", "normal", 1)
    j = rig.canonicalise(tl.render())
    labels = {"composition": "single", "duration": 3.0, "actions": [
        {"category": "arm", "action": "wave", "side": "right", "speed": "normal", "start": 0.3, "end": 2.7}]}
    res = check_motion(j, labels)
    assert res["all"], res
    moved = lambda w: np.linalg.norm(np.diff(j[:, w], axis=0), axis=-1).sum()
    assert moved(rig.R_WRIST) > 3 * moved(rig.L_WRIST)
    wrong = json.loads(json.dumps(labels))
    wrong["actions"][0]["side"] = "left"
    assert not check_motion(j, wrong)["side"]
    wrong["actions"][0]["action"] = "punch"
    wrong["actions"][0]["side"] = "right"
    assert not check_motion(j, wrong)["action"]


@pytest.mark.parametrize("direction", ["forward", "backward", "left", "right"])
def test_walk_direction(direction):
    tl = _standing(101)
    tl.locomotion(0.1, 5.0, "walk", direction, "normal")
    j = rig.canonicalise(tl.render())
    a = {"category": "locomotion", "action": "walk", "gait": "walk", "direction": direction,
         "path": "straight", "speed": "normal", "start": 0.1, "end": 5.0}
    labels = {"composition": "single", "duration": 5.0, "actions": [a]}
    assert check_motion(j, labels)["all"]
    d = j[-1, 0] - j[0, 0]   # +z = facing at frame 0, +x = the character's left
    expect = {"forward": d[2] > 1, "backward": d[2] < -1, "left": d[0] > 1, "right": d[0] < -1}
    assert expect[direction], d
    for other in ("forward", "backward", "left", "right"):
        if other != direction:
            assert not check_motion(j, {**labels, "actions": [dict(a, direction=other)]})["direction"]


def test_clockwise_turns_heading_negative():
    """Seen from above (y up), clockwise = the heading angle about +y decreases (a right turn)."""
    tl = _standing(171)
    tl.locomotion(0.1, 8.4, "walk", "forward", "normal", turn_rate=-2 * np.pi / 7.5)
    j = rig.canonicalise(tl.render())
    a = {"category": "locomotion", "action": "walk", "gait": "walk", "direction": "forward",
         "path": "circle", "turn": "clockwise", "speed": "normal", "start": 0.1, "end": 8.4}
    labels = {"composition": "single", "duration": 8.5, "actions": [a]}
    assert check_motion(j, labels)["all"]
    th = np.unwrap(rig.heading(j))
    assert th[-1] - th[0] < -np.radians(200)
    assert not check_motion(j, {**labels, "actions": [dict(a, turn="counterclockwise")]})["path"]
    m = rig.mirror(j)
    assert check_motion(m, {**labels, "actions": [dict(a, turn="counterclockwise")]})["all"]


def test_gait_and_speed_words_are_told_apart():
    def loco(gait, speed):
        tl = _standing(101)
        tl.locomotion(0.1, 5.0, gait, "forward", speed)
        return rig.canonicalise(tl.render())
    for gait, speed in (("walk", "slow"), ("walk", "fast"), ("jog", "normal"), ("run", "normal")):
        j = loco(gait, speed)
        for g2 in ("walk", "jog", "run"):
            for s2 in ("slow", "normal", "fast"):
                a = {"category": "locomotion", "action": g2, "gait": g2, "direction": "forward",
                     "path": "straight", "speed": s2, "start": 0.1, "end": 5.0}
                res = check_motion(j, {"composition": "single", "duration": 5.0, "actions": [a]})
                assert res["gait"] == (g2 == gait), (gait, g2, res)
                if g2 == gait:
                    assert res["speed"] == (s2 == speed), (gait, speed, s2, res)


def test_captions_name_what_the_labels_say(corpus):
    swap = {"left": "right", "right": "left"}
    for n in names_of(corpus)[:60]:
        labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
        caps = labels["captions"]
        assert len(caps) >= 3 and len(set(caps)) == len(caps)
        for c in caps:
            words = c.rstrip(".").replace(",", "").split()
            if labels["composition"] == "then":
                assert "then" in words, c
            if labels["composition"] == "while":
                assert "while" in words, c
            for a in labels["actions"]:
                if a.get("side") in swap and a["action"] != "stand_on_one_leg":  # "balances on the other leg"
                    assert a["side"] in words, c
                    if len(labels["actions"]) == 1:
                        assert swap[a["side"]] not in words, c
                if a.get("turn"):
                    assert a["turn"] in words, c
                if a.get("speed") == "slow":
                    assert "slowly" in words or "slow" in words, c


def test_tagger_and_lexicon():
    assert C.tag("a man kicks with his left leg.") == "a/DET man/NOUN kick/VERB with/ADP his/DET left/ADJ leg/NOUN"
    assert C.tag("someone does a squat") == "someone/PRON do/VERB a/DET squat/NOUN"
    with pytest.raises(ValueError, match="lexicon"):
        C.tag("a person moonwalks")


def test_bad_labels_are_named():
    j = rig.canonicalise(_standing().render())
    with pytest.raises(ValueError, match="duration"):
        check_motion(j, {"composition": "single", "actions": []})
    with pytest.raises(ValueError, match="category"):
        check_motion(j, {"composition": "single", "duration": 3.0, "actions": [{"action": "fly"}]})
    with pytest.raises(ValueError, match=r"\(T>=4, 22, 3\)"):
        check_motion(np.zeros((10, 21, 3)), {"composition": "single", "duration": 1.0, "actions": []})


def test_cli(tmp_path, capsys):
    from attt2m.corpus.cli import main
    out = tmp_path / "cli"
    assert main(["build", "--out", str(out), "--limit", "6", "--workers", "1"]) == 0
    assert len(list((out / "new_joint_vecs").glob("*.npy"))) == 6
    with pytest.raises(SystemExit):
        main(["build", "--out", str(out), "--limit", "6"])      # not empty
    assert "not empty" in capsys.readouterr().err


def test_stats_command_rewrites_mean_std_from_train(corpus):
    from attt2m.corpus.cli import main

    mean, std = np.load(corpus / "Mean.npy"), np.load(corpus / "Std.npy")
    np.save(corpus / "Std.npy", np.ones_like(std))
    assert main(["stats", str(corpus)]) == 0
    np.testing.assert_array_equal(np.load(corpus / "Std.npy"), std)
    np.testing.assert_array_equal(np.load(corpus / "Mean.npy"), mean)
