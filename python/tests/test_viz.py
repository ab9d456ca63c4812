"""attt2m viz: a PNG contact sheet that shows the real clip (eight bodies twice, the trajectory); clear errors."""
import json
import re
import struct

import numpy as np
import pytest

from attt2m.motion import viz
from attt2m.cli import main as cli_main
from png_helpers import clusters_in_band, colour_mask, read_png


def png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    return struct.unpack(">II", head[16:24])


def test_sheet_from_real_features(humanml3d_dir, tmp_path, capsys):
    out = tmp_path / "sheets" / "sheet.png"
    assert cli_main(["viz", str(humanml3d_dir / "new_joint_vecs" / "000000.npy"), "--out", str(out)]) == 0
    assert png_size(out) == (1600, 900)
    # what the sheet must show: eight bodies in the front row and eight in the side row, each drawn
    # with its left (blue) and right (red) limbs, and the root trajectory below with start and end
    img = read_png(out)
    left, right = colour_mask(img, "#1f5fbf"), colour_mask(img, "#c8322d")
    for top, bottom in [(0, 300), (300, 600)]:        # the front row, the side row
        bodies = clusters_in_band(left | right, top, bottom)
        assert len(bodies) == viz.N_FRAMES, bodies
        for a, b in bodies:
            assert left[top:bottom, a:b].sum() > 50 and right[top:bottom, a:b].sum() > 50, (top, a, b)
    start, end = colour_mask(img, "#2a9d3f"), right    # markers: one in the plot, one in the legend
    assert len(clusters_in_band(start, 600, 900)) == 2 and len(clusters_in_band(end, 600, 900)) == 2
    assert colour_mask(img, "#444444", tol=0.05)[600:].sum() > 100  # the trajectory's line
    m = viz.load_motion(humanml3d_dir / "new_joint_vecs" / "000000.npy")
    assert m.title == "a man kicks something or someone with his left leg."  # from ../texts
    assert m.joints.shape == (116, 22, 3) and m.fps == 20.0


def test_sheet_from_joints_and_generate_json(humanml3d_dir, tmp_path):
    joints = np.load(humanml3d_dir / "new_joints" / "012314.npy")
    m = viz.load_motion(humanml3d_dir / "new_joints" / "012314.npy")
    assert m.skel.name == "t2m" and m.title == "012314"  # no captions for this clip
    doc = {"text": "a person walks in a loop", "seed": 7, "fps": 20, "tokens": [1, 2],
           "joints": joints[:40].round(4).tolist()}
    path = tmp_path / "motion.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "gen.png"
    assert viz.main([str(path), "--out", str(out), "--frames", "4"]) == 0
    assert png_size(out) == (1600, 900)
    assert viz.load_motion(path).title == "a person walks in a loop  (seed 7)"


def test_kit_features_draw(tmp_path):
    from attt2m.motion.features import extract_features
    from attt2m.motion.skeleton import KIT
    from test_features import synthetic_motion

    path = tmp_path / "kit.npy"
    np.save(path, extract_features(synthetic_motion(KIT, T=30), KIT))
    out = tmp_path / "kit.png"
    assert viz.main([str(path), "--out", str(out)]) == 0
    assert png_size(out) == (1600, 900)


@pytest.mark.parametrize("make,match", [
    (lambda p: p.with_suffix(".npy"), r"no such file"),
    (lambda p: (p.with_suffix(".txt").write_text("x"), p.with_suffix(".txt"))[1], r"unsupported file type '\.txt'"),
    (lambda p: (np.save(p.with_suffix(".npy"), np.zeros((10, 100))), p.with_suffix(".npy"))[1],
     r"dim 100 matches no skeleton"),
    (lambda p: (np.save(p.with_suffix(".npy"), np.zeros((10, 23, 3))), p.with_suffix(".npy"))[1],
     r"23 joints matches no skeleton"),
    (lambda p: (np.save(p.with_suffix(".npy"), np.zeros((4,))), p.with_suffix(".npy"))[1],
     r"shape \(4,\) is neither features"),
    (lambda p: (np.save(p.with_suffix(".npy"), np.full((10, 263), np.nan)), p.with_suffix(".npy"))[1],
     r"NaN/inf values \(first at frame 0, dim 0\)"),
    (lambda p: (p.with_suffix(".npy").write_bytes(b"junk"), p.with_suffix(".npy"))[1], r"unreadable or corrupt"),
    (lambda p: (p.with_suffix(".json").write_text("{"), p.with_suffix(".json"))[1], r"not valid JSON"),
    (lambda p: (p.with_suffix(".json").write_text('{"text": "hi"}'), p.with_suffix(".json"))[1],
     r"expected an object with 'joints'"),
    (lambda p: (p.with_suffix(".json").write_text('{"joints": [[[0, 1]]]}'), p.with_suffix(".json"))[1],
     r"joints must be \(T, J, 3\)"),
])
def test_bad_files_give_clear_errors(tmp_path, capsys, make, match):
    path = make(tmp_path / "bad")
    out = tmp_path / "x.png"
    assert viz.main([str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"attt2m viz: {path}: ")
    assert re.search(match, err), err
    assert not out.exists()
