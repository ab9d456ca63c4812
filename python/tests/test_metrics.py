"""The T2M metrics on synthetic embeddings whose answers are known in closed form."""
import numpy as np
import pytest

from attt2m.evaluation import metrics


def test_distance_matrix_matches_pairwise_norms():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 7)), rng.normal(size=(4, 7))
    want = np.linalg.norm(a[:, None] - b[None], axis=2)
    np.testing.assert_allclose(metrics.euclidean_distance_matrix(a, b), want, atol=1e-10)


def test_fid_identical_gaussians_is_zero():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4000, 8))
    y = rng.normal(size=(4000, 8))
    assert metrics.fid(x, x) == pytest.approx(0.0, abs=1e-6)
    # two samples of the same Gaussian: only sampling noise, O(E^2 / N)
    assert 0.0 <= metrics.fid(x, y) < 0.05


def test_fid_of_shifted_gaussian_is_squared_shift():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3000, 6))
    shift = np.array([3.0, -1.0, 0.5, 0.0, 2.0, 0.0])
    # same covariance exactly: the trace term cancels, FID = |shift|^2
    assert metrics.fid(x, x + shift) == pytest.approx(float(shift @ shift), rel=1e-6)


def test_frechet_distance_closed_form_for_diagonal_covariances():
    # 1-D per axis: (m1-m2)^2 + (s1 - s2)^2 summed
    mu1, mu2 = np.array([0.0, 1.0]), np.array([1.0, 1.0])
    s1, s2 = np.array([1.0, 4.0]), np.array([4.0, 1.0])  # variances
    want = 1.0 + (1.0 - 2.0) ** 2 + (2.0 - 1.0) ** 2
    got = metrics.frechet_distance(mu1, np.diag(s1), mu2, np.diag(s2))
    assert got == pytest.approx(want, rel=1e-9)


def test_r_precision_of_perfect_matches_is_one_and_mm_dist_zero():
    rng = np.random.default_rng(3)
    e = rng.normal(size=(96, 16))
    top, mmd = metrics.r_precision(e, e.copy(), batch_size=32)
    np.testing.assert_allclose(top, [1.0, 1.0, 1.0])
    assert mmd == pytest.approx(0.0, abs=1e-6)


def test_r_precision_of_random_pairs_is_chance():
    # text i is unrelated to motion i: the true motion's rank is uniform over 32 places
    rng = np.random.default_rng(4)
    t, m = rng.normal(size=(32 * 400, 8)), rng.normal(size=(32 * 400, 8))
    top, _ = metrics.r_precision(t, m, batch_size=32)
    np.testing.assert_allclose(top, [1 / 32, 2 / 32, 3 / 32], atol=0.006)


def test_r_precision_known_ranks():
    # 1-D embeddings: text i sits at i; motion i at i + offset_i, others far away
    t = np.arange(32, dtype=float)[:, None] * 100.0
    m = t.copy()
    # text 0 at 0: its own motion moved to 250 is behind motions 1 (100) and 2 (200): rank 3
    m[0] = 250.0
    top, mmd = metrics.r_precision(t, m, batch_size=32)
    # every other text still finds its own motion first (distance 0)
    np.testing.assert_allclose(top, [31 / 32, 31 / 32, 32 / 32])
    assert mmd == pytest.approx(250.0 / 32)
    assert metrics.mm_dist(t, m) == pytest.approx(250.0 / 32)


def test_r_precision_drops_partial_batch_and_rejects_too_few():
    e = np.eye(40)
    top, _ = metrics.r_precision(e, e, batch_size=32)
    np.testing.assert_allclose(top, 1.0)
    with pytest.raises(ValueError, match="full batch of 32"):
        metrics.r_precision(e[:31], e[:31], batch_size=32)


def test_diversity_of_known_points():
    # points on two far-apart spots: a random pair is either 0 or 10 apart
    e = np.zeros((1000, 3))
    e[500:, 0] = 10.0
    d = metrics.diversity(e, n_pairs=300, rng=np.random.default_rng(5))
    assert 3.5 < d < 6.5  # expectation 5 (half the pairs straddle)
    assert metrics.diversity(np.ones((300, 4)), n_pairs=300) == 0.0
    with pytest.raises(ValueError, match="at least 300 motions"):
        metrics.diversity(e[:299], n_pairs=300)


def test_diversity_exact_on_a_simplex():
    # unit basis vectors are all sqrt(2) apart: each pair gives sqrt(2) unless both draws coincide
    e = np.eye(400)
    rng = np.random.default_rng(6)
    first, second = rng.choice(400, 300, replace=False), rng.choice(400, 300, replace=False)
    want = np.sqrt(2) * np.mean(first != second)
    assert metrics.diversity(e, n_pairs=300, rng=np.random.default_rng(6)) == pytest.approx(want)


def test_multimodality_known_answer():
    # text k: its 30 samples sit on the corners of a simplex scaled by (k+1) (pairwise k+1 apart)
    base = np.eye(30) / np.sqrt(2)  # pairwise distance 1
    emb = np.stack([base * (k + 1) for k in range(4)])  # (4, 30, 30)
    rng = np.random.default_rng(7)
    first, second = rng.choice(30, 10, replace=False), rng.choice(30, 10, replace=False)
    want = np.mean([(k + 1) * np.mean(first != second) for k in range(4)])
    assert metrics.multimodality(emb, n_pairs=10, rng=np.random.default_rng(7)) == pytest.approx(want)
    # identical samples per text: 0
    assert metrics.multimodality(np.ones((5, 30, 8)), n_pairs=10) == 0.0
    with pytest.raises(ValueError, match="at least 10 samples"):
        metrics.multimodality(np.ones((5, 9, 8)), n_pairs=10)


def test_multimodality_with_disjoint_draws_is_exact():
    # two samples per text, 1 pair: draws are single indices; fix rng so they differ
    emb = np.array([[[0.0, 0.0], [3.0, 4.0]], [[1.0, 1.0], [1.0, 1.0]]])  # text 0: 5 apart; text 1: 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        a = rng.choice(2, 1, replace=False)
        b = rng.choice(2, 1, replace=False)
        want = 0.0 if a[0] == b[0] else 2.5
        assert metrics.multimodality(emb, n_pairs=1, rng=np.random.default_rng(seed)) == pytest.approx(want)


def test_mean_interval():
    mean, ci = metrics.mean_interval([1.0, 3.0] * 10)
    assert mean == pytest.approx(2.0)
    assert ci == pytest.approx(1.96 * 1.0 / np.sqrt(20))
    with pytest.raises(ValueError):
        metrics.mean_interval([])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="NaN"):
        metrics.fid(np.full((10, 2), np.nan), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="differ in shape"):
        metrics.r_precision(np.zeros((32, 3)), np.zeros((32, 4)))
