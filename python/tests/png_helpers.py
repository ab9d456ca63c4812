"""What a matplotlib PNG shows, read back from its pixels: colours per panel of a grid, clusters."""
from __future__ import annotations

import numpy as np

C = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"]  # matplotlib's first colours: C0 C1 C2 C3


def read_png(path) -> np.ndarray:
    """(H, W, 3) RGB in 0..1."""
    import matplotlib.image as mpimg

    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return mpimg.imread(path)[..., :3]


def colour_mask(img, hex_colour, tol=0.12):
    """(H, W) bool: pixels within tol of the colour."""
    c = np.array([int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return np.abs(img[..., :3] - c).max(-1) < tol


def per_panel(img, hex_colour, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) pixel counts of the colour in an even grid over the figure (a subplots grid)."""
    m = colour_mask(img, hex_colour)
    H, W = m.shape
    return np.array([[m[r * H // rows:(r + 1) * H // rows, c * W // cols:(c + 1) * W // cols].sum()
                      for c in range(cols)] for r in range(rows)])


def clusters_in_band(mask, top, bottom):
    """(start, end) x ranges of the mask's pixel clusters in rows top..bottom."""
    cols = mask[top:bottom].any(0).astype(int)
    edges = np.diff(np.r_[0, cols, 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))
