"""The T2M evaluation metrics (Guo et al. 2022), pure numpy/scipy.

Every function takes evaluator embeddings (text and/or motion, (N, E) float arrays) and follows
the field's reference code:
- R-precision: in a batch of 32, each text ranks the 32 motions by Euclidean distance; top-k hit
  when its own motion is among the k nearest. Summed over the batches, divided by the pairs.
- MM-Dist: mean Euclidean distance between matched text and motion embeddings.
- FID: Frechet distance between Gaussians fitted to real and generated motion embeddings.
- Diversity: mean distance of `n_pairs` random pairs of motion embeddings.
- MultiModality: per text, mean distance of `n_pairs` random pairs among its generations.
- Repetitions are summarised as mean and a 95% interval 1.96 * std / sqrt(n) (std over the
  repetitions, population form, as in the reference code).
"""
from __future__ import annotations

import numpy as np
from scipy import linalg


def _as_2d(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (N, E), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: contains NaN or inf")
    return x


def euclidean_distance_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, E), (M, E) -> (N, M) Euclidean distances."""
    a, b = _as_2d(a, "a"), _as_2d(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"embedding sizes differ: {a.shape[1]} vs {b.shape[1]}")
    d2 = (a * a).sum(1)[:, None] - 2.0 * a @ b.T + (b * b).sum(1)[None, :]
    return np.sqrt(np.maximum(d2, 0.0))


def top_k_hits(dist: np.ndarray, top_k: int = 3) -> np.ndarray:
    """(N, N) text-to-motion distances, true pairs on the diagonal -> (N, top_k) bool:
    [i, k] is True when motion i is among the k+1 nearest of text i. Ties are broken by
    index order (a stable sort), as argsort does in the reference code."""
    n = dist.shape[0]
    if dist.shape != (n, n):
        raise ValueError(f"distance matrix must be square, got {dist.shape}")
    order = np.argsort(dist, axis=1, kind="stable")  # (N, N) motion indices, nearest first
    rank_hit = order == np.arange(n)[:, None]  # (N, N) one True per row
    return np.cumsum(rank_hit, axis=1)[:, :top_k].astype(bool)


def r_precision(text_emb: np.ndarray, motion_emb: np.ndarray, batch_size: int = 32,
                top_k: int = 3) -> tuple[np.ndarray, float]:
    """Matched (N, E) text and motion embeddings (row i of each is one pair), taken in order in
    batches of `batch_size` (a last partial batch is dropped, as the reference data loader
    does). Returns (top-1..top_k precision (top_k,), MM-Dist)."""
    text_emb, motion_emb = _as_2d(text_emb, "text_emb"), _as_2d(motion_emb, "motion_emb")
    if text_emb.shape != motion_emb.shape:
        raise ValueError(f"text and motion embeddings differ in shape: {text_emb.shape} vs {motion_emb.shape}")
    n_batches = len(text_emb) // batch_size
    if n_batches == 0:
        raise ValueError(f"R-precision needs at least one full batch of {batch_size} pairs, got {len(text_emb)}")
    hits = np.zeros(top_k)
    dist_sum = 0.0
    for b in range(n_batches):
        sl = slice(b * batch_size, (b + 1) * batch_size)
        dist = euclidean_distance_matrix(text_emb[sl], motion_emb[sl])  # (32, 32)
        hits += top_k_hits(dist, top_k).sum(0)
        dist_sum += np.trace(dist)
    n = n_batches * batch_size
    return hits / n, dist_sum / n


def mm_dist(text_emb: np.ndarray, motion_emb: np.ndarray) -> float:
    """Mean distance between matched text and motion embeddings (all pairs)."""
    text_emb, motion_emb = _as_2d(text_emb, "text_emb"), _as_2d(motion_emb, "motion_emb")
    if text_emb.shape != motion_emb.shape:
        raise ValueError(f"text and motion embeddings differ in shape: {text_emb.shape} vs {motion_emb.shape}")
    return float(np.linalg.norm(text_emb - motion_emb, axis=1).mean())


def gaussian_stats(emb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, E) -> mean (E,), covariance (E, E) (unbiased, as np.cov)."""
    emb = _as_2d(emb, "emb")
    if len(emb) < 2:
        raise ValueError(f"need at least 2 embeddings for a covariance, got {len(emb)}")
    return emb.mean(0), np.cov(emb, rowvar=False)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray,
                     eps: float = 1e-6) -> float:
    """|mu1 - mu2|^2 + tr(S1 + S2 - 2 (S1 S2)^1/2), with the reference code's fix for a
    singular product (add eps to the diagonals) and its rejection of a large imaginary part."""
    mu1, mu2 = np.atleast_1d(mu1).astype(np.float64), np.atleast_1d(mu2).astype(np.float64)
    sigma1, sigma2 = np.atleast_2d(sigma1).astype(np.float64), np.atleast_2d(sigma2).astype(np.float64)
    if mu1.shape != mu2.shape or sigma1.shape != sigma2.shape:
        raise ValueError(f"Gaussian statistics differ in shape: {mu1.shape}/{sigma1.shape} vs {mu2.shape}/{sigma2.shape}")
    diff = mu1 - mu2
    covmean = linalg.sqrtm(sigma1 @ sigma2)
    if not np.isfinite(covmean).all():
        offset = np.eye(sigma1.shape[0]) * eps
        covmean = linalg.sqrtm((sigma1 + offset) @ (sigma2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            raise ValueError(f"FID: imaginary component {np.max(np.abs(covmean.imag))} in the matrix square root")
        covmean = covmean.real
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean))


def fid(real_emb: np.ndarray, gen_emb: np.ndarray) -> float:
    """Frechet distance between real and generated motion embeddings (N, E), (M, E)."""
    return frechet_distance(*gaussian_stats(real_emb), *gaussian_stats(gen_emb))


def diversity(emb: np.ndarray, n_pairs: int = 300, rng: np.random.Generator | None = None) -> float:
    """Mean distance between `n_pairs` random pairs of the (N, E) embeddings: two independent
    draws of `n_pairs` distinct indices each, as in the reference code (needs N >= n_pairs)."""
    emb = _as_2d(emb, "emb")
    if len(emb) < n_pairs:
        raise ValueError(f"diversity over {n_pairs} pairs needs at least {n_pairs} motions, got {len(emb)}")
    rng = np.random.default_rng() if rng is None else rng
    first = rng.choice(len(emb), n_pairs, replace=False)
    second = rng.choice(len(emb), n_pairs, replace=False)
    return float(np.linalg.norm(emb[first] - emb[second], axis=1).mean())


def multimodality(emb: np.ndarray, n_pairs: int = 10, rng: np.random.Generator | None = None) -> float:
    """(N_texts, S, E) embeddings of S generations per text -> mean distance of `n_pairs` random
    pairs per text (two draws of `n_pairs` distinct sample indices, as in the reference code)."""
    emb = np.asarray(emb, dtype=np.float64)
    if emb.ndim != 3:
        raise ValueError(f"multimodality: expected (N_texts, S, E), got shape {emb.shape}")
    n_texts, n_samples, _ = emb.shape
    if n_samples < n_pairs:
        raise ValueError(f"multimodality over {n_pairs} pairs needs at least {n_pairs} samples per text, got {n_samples}")
    rng = np.random.default_rng() if rng is None else rng
    first = rng.choice(n_samples, n_pairs, replace=False)
    second = rng.choice(n_samples, n_pairs, replace=False)
    return float(np.linalg.norm(emb[:, first] - emb[:, second], axis=2).mean())


def mean_interval(values) -> tuple[float, float]:
    """Repetitions -> (mean, 95% half-interval 1.96 * std / sqrt(n)); std in population form."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or len(v) == 0:
        raise ValueError(f"mean_interval: expected a non-empty 1-D list of repetitions, got shape {v.shape}")
    return float(v.mean()), float(1.96 * v.std() / np.sqrt(len(v)))
