"""Numpy quaternion and 6D-rotation helpers. Quaternions are (w, x, y, z), float64, and act on
column vectors: qrot(q, v) = q v q^-1. All functions broadcast over leading axes."""
from __future__ import annotations

import numpy as np


def qnormalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def qinv(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (its conjugate)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qmul(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product q r (apply r first, then q)."""
    w1, x1, y1, z1 = np.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(r, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    u = q[..., 1:]
    uv = np.cross(u, v)
    return v + 2.0 * (q[..., :1] * uv + np.cross(u, uv))


def qbetween(v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """The shortest-arc unit quaternion turning direction v0 into direction v1 (w >= 0).
    For opposite vectors it turns by pi about an axis perpendicular to v0."""
    v0, v1 = np.broadcast_arrays(v0, v1)
    w = np.linalg.norm(v0, axis=-1) * np.linalg.norm(v1, axis=-1) + (v0 * v1).sum(-1)
    q = np.concatenate([w[..., None], np.cross(v0, v1)], axis=-1)
    n = np.linalg.norm(q, axis=-1)
    opposite = n <= 1e-9 * np.linalg.norm(v0, axis=-1) * np.linalg.norm(v1, axis=-1)
    if np.any(opposite):
        a = v0[opposite]
        # any axis perpendicular to a: cross with the coordinate axis least aligned with it
        helper = np.eye(3)[np.argmin(np.abs(a), axis=-1)]
        axis = np.cross(a, helper)
        q[opposite] = np.concatenate([np.zeros((len(a), 1)), axis], axis=-1)
        n = np.linalg.norm(q, axis=-1)
    return q / n[..., None]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) -> (..., 3, 3) rotation matrices."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    s = 2.0 / (q * q).sum(-1)
    m = np.stack([1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w),
                  s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w),
                  s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)], axis=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_cont6d(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two matrix columns, column after column (HumanML3D)."""
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def quat_to_cont6d(q: np.ndarray) -> np.ndarray:
    return matrix_to_cont6d(quat_to_matrix(q))


def cont6d_to_matrix(c: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (Zhou et al. 2019)."""
    x = c[..., 0:3] / np.linalg.norm(c[..., 0:3], axis=-1, keepdims=True)
    z = np.cross(x, c[..., 3:6])
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def yrot_quat(half_angle: np.ndarray) -> np.ndarray:
    """(...,) -> (..., 4): (cos a, 0, sin a, 0), a rotation by 2a about +y."""
    z = np.zeros_like(half_angle)
    return np.stack([np.cos(half_angle), z, np.sin(half_angle), z], axis=-1)
