"""Readers for the released HumanML3D / KIT-ML layout: the real clip, and broken files."""
import shutil

import numpy as np
import pytest

from attt2m.data.readers import (Caption, DatasetError, infer_skeleton, load_dataset, parse_caption,
                         read_mean_std, read_motion, read_split, read_texts)
from attt2m.motion.skeleton import KIT, T2M


@pytest.fixture
def real_root(humanml3d_dir, tmp_path):
    """A dataset folder around the real clip 000000 (copied into tmp_path only for the test)."""
    root = tmp_path / "HumanML3D"
    for sub in ("new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True)
    shutil.copy(humanml3d_dir / "new_joint_vecs" / "000000.npy", root / "new_joint_vecs")
    shutil.copy(humanml3d_dir / "texts" / "000000.txt", root / "texts")
    for f in ("Mean.npy", "Std.npy"):
        shutil.copy(humanml3d_dir / f, root)
    (root / "train.txt").write_text("000000\n")
    return root


def test_real_clip_loads(real_root, humanml3d_dir):
    entries = load_dataset(real_root, "train")
    assert len(entries) == 1
    e = entries[0]
    assert e.name == e.clip == "000000" and e.start_frame == 0
    assert e.features.dtype == np.float32 and e.features.shape == (116, 263)
    np.testing.assert_array_equal(e.features, np.load(humanml3d_dir / "new_joint_vecs" / "000000.npy"))
    assert len(e.captions) == 4
    c = e.captions[0]
    assert c.text == "a man kicks something or someone with his left leg."
    assert c.tokens[:3] == ("a/DET", "man/NOUN", "kick/VERB") and c.whole
    mean, std = read_mean_std(real_root, T2M)
    assert mean.shape == std.shape == (263,) and (std > 0).all()
    assert read_split(real_root, "train") == ["000000"]


def test_real_texts_parse(humanml3d_dir):
    caps = read_texts(humanml3d_dir / "texts" / "000000.txt")
    assert [c.text for c in caps][-1] == "he is flying kick with his left leg"
    assert all(c.start == c.end == 0.0 for c in caps)
    assert [len(c.tokens) for c in caps] == [10, 15, 11, 8]


def make_root(tmp_path, clips, splits=None, dim=263):
    """clips: name -> (frames, [text lines])."""
    root = tmp_path / "ds"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    rng = np.random.default_rng(0)
    for name, (T, lines) in clips.items():
        np.save(root / "new_joint_vecs" / f"{name}.npy", rng.normal(size=(T, dim)).astype(np.float32))
        (root / "texts" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    for split, names in (splits or {"train": list(clips)}).items():
        (root / f"{split}.txt").write_text("\n".join(names) + "\n")
    np.save(root / "Mean.npy", np.zeros(dim, np.float32))
    np.save(root / "Std.npy", np.ones(dim, np.float32))
    return root


WHOLE = "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0"


def test_sub_clips_and_length_filter(tmp_path):
    root = make_root(tmp_path, {
        "c1": (150, [WHOLE,
                     "then jumps.#then/ADV jump/VERB#2.0#5.0",  # frames 40..100
                     "jumps up.#jump/VERB up/ADV#2.0#5.0",  # the same span: shared entry
                     "a short bit.#a/DET short/ADJ bit/NOUN#0.0#1.0",  # 20 frames < 40
                     "the end.#the/DET end/NOUN#5.5#9.0"]),  # 110..180, clamped to 150
        "c2": (30, [WHOLE]),  # too short as a whole
        "c3": (250, [WHOLE, "middle part.#middle/ADJ part/NOUN#1.0#6.0"]),  # whole too long
    }, splits={"train": ["c1", "c2", "c3"], "test_unseen": ["c2"]})
    entries = {e.name: e for e in load_dataset(root, "train")}
    assert sorted(entries) == ["c1", "c1@110-150", "c1@40-100", "c3@20-120"]
    sub = entries["c1@40-100"]
    assert sub.clip == "c1" and sub.start_frame == 40 and sub.features.shape == (60, 263)
    np.testing.assert_array_equal(sub.features, entries["c1"].features[40:100])
    assert [c.text for c in sub.captions] == ["then jumps.", "jumps up."]
    assert all(c.whole for c in sub.captions) and [c.start for c in sub.timed] == [2.0, 2.0]
    assert [c.text for c in entries["c1"].captions] == ["a person walks forward."]
    # configurable limits; any split name
    names = {e.name for e in load_dataset(root, "train", min_frames=10, max_frames=300)}
    assert {"c1@0-20", "c2", "c3"} <= names
    assert [e.name for e in load_dataset(root, "test_unseen", min_frames=1)] == ["c2"]


def test_kit_layout_inferred(tmp_path):
    root = make_root(tmp_path, {"00001": (60, [WHOLE, "part.#part/NOUN#1.0#4.0"])}, dim=251)
    entries = load_dataset(root, "train")
    assert [e.name for e in entries] == ["00001", "00001@12-50"]  # 12.5 fps: int(12.5), int(50.0)
    assert infer_skeleton(251) is KIT and infer_skeleton(263) is T2M
    assert read_mean_std(root)[0].shape == (251,)


def expect(match, fn, *args, **kw):
    with pytest.raises(DatasetError, match=match) as info:
        fn(*args, **kw)
    return info.value


def test_bad_motion_files(tmp_path):
    root = make_root(tmp_path, {"a": (50, [WHOLE])})
    m = root / "new_joint_vecs" / "a.npy"
    np.save(m, np.zeros((50, 262), np.float32))
    err = expect(r"a\.npy: .*dim 262 matches no skeleton", load_dataset, root, "train")
    assert err.path == m
    expect(r"a\.npy: has feature dim 262, skeleton kit needs 251", read_motion, m, KIT)
    np.save(m, np.zeros((50, 22, 3), np.float32))
    expect(r"a\.npy: expected features \(T, D\), got shape \(50, 22, 3\)", load_dataset, root, "train")
    x = np.zeros((50, 263), np.float32)
    x[7, 12] = np.nan
    np.save(m, x)
    expect(r"a\.npy: 1 NaN/inf values \(first at frame 7, dim 12\)", load_dataset, root, "train")
    m.write_bytes(b"\x93NUMPY garbage")
    expect(r"a\.npy: unreadable or corrupt \.npy", load_dataset, root, "train")
    np.save(m, np.zeros((0, 263), np.float32))
    expect(r"a\.npy: has no frames", load_dataset, root, "train")
    np.save(m, np.array([{"x": 1}], dtype=object))
    expect(r"a\.npy: unreadable or corrupt", load_dataset, root, "train")
    np.save(m, np.zeros((50, 263), np.int64))
    expect(r"a\.npy: dtype int64", load_dataset, root, "train")


def test_bad_text_files(tmp_path):
    root = make_root(tmp_path, {"a": (50, [WHOLE])})
    t = root / "texts" / "a.txt"
    for body, match in [
        ("\n\n", r"a\.txt: no captions"),
        ("#a/DET#0.0#0.0\n", r"a\.txt: line 1: empty caption"),
        (WHOLE + "\njust a caption\n", r"a\.txt: line 2: expected 'caption#tokens#start#end'"),
        ("walks.#walk/VERB#zero#0.0\n", r"line 1: start/end 'zero'/'0.0' are not numbers"),
        ("walks.#walk/VERB#3.0#1.0\n", r"line 1: end 1.0 is not after start 3.0"),
        ("walks.#walk/VERB#-1.0#1.0\n", r"line 1: start/end -1.0/1.0 must be finite and >= 0"),
        ("walks.#walk VERB#0.0#0.0\n", r"line 1: token 'walk' is not word/POS"),
        ("walks.##0.0#0.0\n", r"line 1: no tokens"),
    ]:
        t.write_text(body)
        expect(match, load_dataset, root, "train")
    t.write_bytes(b"\xff\xfe bad")
    expect(r"a\.txt: not UTF-8", read_texts, t)
    # a '#' inside the caption is fine (parsed from the right); 'nan' times mean the whole clip
    c = parse_caption("take #1 of a walk.#walk/VERB#nan#nan")
    assert c == Caption("take #1 of a walk.", ("walk/VERB",), 0.0, 0.0)


def test_bad_split_and_layout(tmp_path):
    root = make_root(tmp_path, {"a": (50, [WHOLE])})
    expect(r"val\.txt: no split file 'val' \(splits here: \['train'\]\)", load_dataset, root, "val")
    (root / "train.txt").write_text("a\nb\n")
    err = expect(r"new_joint_vecs/b\.npy: missing: listed in .*train\.txt", load_dataset, root, "train")
    assert err.path.name == "b.npy"
    np.save(root / "new_joint_vecs" / "b.npy", np.zeros((50, 263), np.float32))
    expect(r"texts/b\.txt: missing: listed in", load_dataset, root, "train")
    (root / "train.txt").write_text("a\na\n")
    expect(r"train\.txt: line 2: 'a' is listed twice", read_split, root, "train")
    (root / "train.txt").write_text("\n")
    expect(r"train\.txt: the split lists no clips", read_split, root, "train")
    (root / "train.txt").write_text("a\n")
    np.save(root / "new_joint_vecs" / "b.npy", np.zeros((50, 251), np.float32))
    (root / "texts" / "b.txt").write_text(WHOLE)
    (root / "train.txt").write_text("a\nb\n")
    expect(r"b\.npy: has feature dim 251, skeleton t2m needs 263", load_dataset, root, "train")
    np.save(root / "Std.npy", np.r_[np.ones(262), 0.0].astype(np.float32))
    expect(r"Std\.npy: std <= 0 at dim 262", read_mean_std, root)
    np.save(root / "Std.npy", np.ones(251, np.float32))
    expect(r"Std\.npy: has 251 dims, skeleton t2m needs 263", read_mean_std, root, T2M)
    expect(r"Std\.npy: has 251 dims but Mean\.npy has 263", read_mean_std, root)
    shutil.rmtree(root / "texts")
    expect(r"texts: missing folder", load_dataset, root, "train")
