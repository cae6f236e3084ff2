"""Paired tests and bootstrap intervals against values worked out by hand."""

from math import comb

import numpy as np
import pytest
from scipy.stats import binomtest

from vprbench.stats import (
    McNemarResult,
    bootstrap_ci,
    holm,
    mcnemar_exact,
    paired_bootstrap_ci_many,
    paired_bootstrap_diff_ci,
)


def _pairs(b: int, c: int, both: int = 0, neither: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Paired outcomes with the given 2x2 table (b: only baseline right, c: only current)."""
    baseline = np.array([1] * b + [0] * c + [1] * both + [0] * neither, bool)
    current = np.array([0] * b + [1] * c + [1] * both + [0] * neither, bool)
    return baseline, current


def _binom_cdf_half(k: int, m: int) -> float:
    """P[X <= k], X ~ Binomial(m, 1/2), from binomial coefficients."""
    return sum(comb(m, i) for i in range(k + 1)) / 2**m


class TestMcNemar:
    def test_no_discordant_pairs(self):
        # b + c = 0: the runs agree everywhere, nothing to test -> p = 1 either way.
        base, cur = _pairs(0, 0, both=7, neither=3)
        for alternative in ("two-sided", "worse"):
            r = mcnemar_exact(base, cur, alternative=alternative)
            assert (r.b, r.c, r.n, r.n_discordant) == (0, 0, 10, 0)
            assert r.p_value == 1.0

    def test_five_to_zero(self):
        # m = 5: P[X <= 0] = P[X >= 5] = 1/32; two-sided doubles it.
        base, cur = _pairs(5, 0, both=4)
        r = mcnemar_exact(base, cur)
        assert r == McNemarResult(
            b=5, c=0, n=9, p_value=pytest.approx(0.0625), alternative="two-sided"
        )
        assert mcnemar_exact(base, cur, alternative="worse").p_value == pytest.approx(1 / 32)

    def test_three_to_one(self):
        # m = 4: P[X <= 1] = (C(4,0) + C(4,1)) / 16 = 5/16 -> two-sided 10/16 = 0.625.
        # worse: P[X >= 3] = (C(4,3) + C(4,4)) / 16 = 5/16.
        base, cur = _pairs(3, 1, neither=2)
        assert mcnemar_exact(base, cur).p_value == pytest.approx(0.625)
        assert mcnemar_exact(base, cur, alternative="worse").p_value == pytest.approx(5 / 16)

    def test_ten_to_two(self):
        # m = 12: P[X <= 2] = (1 + 12 + 66) / 4096 = 79/4096 -> two-sided 158/4096.
        # worse: P[X >= 10] = (C(12,10) + C(12,11) + C(12,12)) / 4096 = 79/4096 too.
        base, cur = _pairs(10, 2, both=30)
        assert _binom_cdf_half(2, 12) == 79 / 4096
        assert mcnemar_exact(base, cur).p_value == pytest.approx(158 / 4096)
        assert mcnemar_exact(base, cur, alternative="worse").p_value == pytest.approx(79 / 4096)

    def test_improvement_is_not_a_drop(self):
        # Current better on 10, worse on 2: worse-p = P[X >= 2], m = 12 = 1 - P[X <= 1].
        base, cur = _pairs(2, 10)
        expected = 1 - _binom_cdf_half(1, 12)
        assert mcnemar_exact(base, cur, alternative="worse").p_value == pytest.approx(expected)
        assert expected > 0.99

    def test_balanced_is_capped_at_one(self):
        # b = c: 2 P[X <= b] > 1, capped.
        base, cur = _pairs(4, 4)
        assert mcnemar_exact(base, cur).p_value == 1.0

    @pytest.mark.parametrize("b", [0, 1, 2, 5, 9, 17, 40])
    @pytest.mark.parametrize("c", [0, 1, 3, 8, 25])
    def test_agrees_with_scipy_and_hand(self, b, c):
        base, cur = _pairs(b, c, both=3, neither=2)
        two = mcnemar_exact(base, cur).p_value
        worse = mcnemar_exact(base, cur, alternative="worse").p_value
        m = b + c
        if m == 0:
            assert two == worse == 1.0
            return
        assert two == pytest.approx(binomtest(b, m, 0.5).pvalue, rel=1e-10)
        assert worse == pytest.approx(binomtest(b, m, 0.5, alternative="greater").pvalue, rel=1e-10)
        assert two == pytest.approx(min(1.0, 2 * _binom_cdf_half(min(b, c), m)), rel=1e-10)
        assert worse == pytest.approx(1 - _binom_cdf_half(b - 1, m) if b else 1.0, rel=1e-10)

    def test_accepts_zero_one_numbers(self):
        r = mcnemar_exact(np.array([1, 1, 0, 1]), np.array([0.0, 1.0, 1.0, 0.0]))
        assert (r.b, r.c, r.n) == (2, 1, 4)

    @pytest.mark.parametrize(
        ("baseline", "current", "match"),
        [
            (np.ones(3, bool), np.ones(4, bool), "same queries"),
            (np.ones(0, bool), np.ones(0, bool), "baseline is empty"),
            (np.ones((2, 2), bool), np.ones((2, 2), bool), "baseline must be 1-D"),
            (np.ones(3, bool), np.array([0, 2, 1]), "current must hold only 0/1"),
            (np.array([0.0, np.nan]), np.ones(2, bool), "baseline must hold only 0/1"),
            (np.array(["a", "b"]), np.ones(2, bool), "baseline must be boolean"),
        ],
    )
    def test_bad_input(self, baseline, current, match):
        with pytest.raises(ValueError, match=match):
            mcnemar_exact(baseline, current)

    def test_bad_alternative(self):
        with pytest.raises(ValueError, match="alternative"):
            mcnemar_exact(np.ones(2, bool), np.ones(2, bool), alternative="less")


class TestHolm:
    def test_known_list(self):
        # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04
        # running max: 0.02, 0.03, 0.06, 0.06 -> back in input order:
        np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])

    def test_capped_at_one(self):
        # 0.2*3 = 0.6, 0.5*2 = 1.0, 0.9*1 = 0.9 -> max 1.0; 0.6 stays.
        np.testing.assert_allclose(holm([0.9, 0.2, 0.5]), [1.0, 0.6, 1.0])
        assert holm([0.7, 0.8]).max() <= 1.0

    def test_single_p_is_unchanged(self):
        np.testing.assert_allclose(holm([0.037]), [0.037])

    def test_ties_and_monotone(self):
        p = np.random.default_rng(1).uniform(size=50)
        p[10] = p[20]
        adj = holm(p)
        order = np.argsort(p, kind="stable")
        assert np.all(np.diff(adj[order]) >= 0)
        assert np.all(adj >= p)
        assert adj[10] == adj[20]

    @pytest.mark.parametrize(
        ("p", "match"),
        [([], "empty"), ([0.1, np.nan], "NaN"), ([0.1, 1.5], r"\[0, 1\]"), ([[0.1]], "flat")],
    )
    def test_bad_input(self, p, match):
        with pytest.raises(ValueError, match=match):
            holm(p)


class TestBootstrap:
    def test_coverage_bernoulli(self):
        # 200 samples of n = 200 Bernoulli(0.7) queries; a 95% CI should hold 70% ~95% of
        # the time (binomial sd of the share at 200 repetitions: ~0.015).
        rng = np.random.default_rng(123)
        samples = rng.random((200, 200)) < 0.7
        cis = [bootstrap_ci(s, n_boot=500, seed=i) for i, s in enumerate(samples)]
        covered = np.mean([lo <= 70.0 <= hi for lo, hi in cis])
        assert 0.90 <= covered <= 0.985

    def test_interval_brackets_mean_and_width(self):
        x = np.arange(400) % 4 != 0  # mean 75%
        lo, hi = bootstrap_ci(x, n_boot=1000)
        assert lo < 75.0 < hi
        # sd of the mean: 100 sqrt(0.75 * 0.25 / 400) = 2.17 -> 95% width ~ 8.5 points
        assert 7.0 < hi - lo < 10.0

    def test_constant_outcomes(self):
        assert bootstrap_ci(np.zeros(30, bool)) == (0.0, 0.0)
        assert bootstrap_ci(np.ones(30, int)) == (100.0, 100.0)

    def test_deterministic(self):
        x = np.random.default_rng(0).random(300) < 0.4
        assert bootstrap_ci(x, seed=7) == bootstrap_ci(x, seed=7)
        assert bootstrap_ci(x, seed=7) != bootstrap_ci(x, seed=8)

    def test_chunking_bounds_memory_without_changing_rows(self, monkeypatch):
        # Many chunks (of 3 resamples) must give the same interval for a row alone or in
        # a stack, and valid results.
        import vprbench.stats as stats

        monkeypatch.setattr(stats, "_CHUNK_ELEMENTS", 3 * 50)
        x = np.random.default_rng(2).random((4, 50)) < 0.5
        many = paired_bootstrap_ci_many(x, n_boot=101, seed=5)
        for row, ci in zip(x, many, strict=True):
            assert bootstrap_ci(row, n_boot=101, seed=5) == tuple(ci)

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            ({"outcomes": np.ones(0, bool)}, "empty"),
            ({"outcomes": np.ones((2, 3), bool)}, "1-D"),
            ({"outcomes": np.array([0.5, 1.0])}, "0/1"),
            ({"outcomes": np.ones(5, bool), "n_boot": 0}, "n_boot"),
            ({"outcomes": np.ones(5, bool), "n_boot": 2.5}, "n_boot"),
            ({"outcomes": np.ones(5, bool), "level": 1.0}, "level"),
            ({"outcomes": np.ones(5, bool), "level": 95}, "level"),
        ],
    )
    def test_bad_input(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            bootstrap_ci(**kwargs)


class TestPairedDiff:
    def test_identical_arrays(self):
        x = np.random.default_rng(3).random(200) < 0.6
        assert paired_bootstrap_diff_ci(x, x) == (0.0, 0.0)

    def test_strictly_worse_on_30_of_200(self):
        # Observed difference: -30 / 200 = -15 points. Only the 30 discordant queries
        # vary: count ~ Bin(200, 0.15), sd 100 sqrt(0.15 * 0.85 / 200) = 2.5 points.
        base = np.ones(200, bool)
        cur = base.copy()
        cur[np.arange(30) * 6] = False
        lo, hi = paired_bootstrap_diff_ci(base, cur)
        assert hi < 0.0
        assert (lo + hi) / 2 == pytest.approx(-15.0, abs=1.0)
        assert 8.0 < hi - lo < 12.0

    def test_pairing_narrows_the_interval(self):
        # Current = baseline with 10 of 300 queries lost: paired resampling sees only the
        # 10 flips, far less noise than two independent intervals would suggest.
        rng = np.random.default_rng(4)
        base = rng.random(300) < 0.7
        cur = base.copy()
        cur[np.flatnonzero(base)[:10]] = False
        lo, hi = paired_bootstrap_diff_ci(base, cur, seed=1)
        b_lo, b_hi = bootstrap_ci(base, seed=1)
        assert hi - lo < (b_hi - b_lo) / 2

    def test_consistent_with_many(self):
        # The same seed uses the same resampled indices as paired_bootstrap_ci_many.
        rng = np.random.default_rng(5)
        base, cur = rng.random((2, 120)) < 0.5
        ci_many = paired_bootstrap_ci_many(np.stack([base, cur]), n_boot=300, seed=9)
        assert tuple(ci_many[0]) == bootstrap_ci(base, n_boot=300, seed=9)
        assert paired_bootstrap_diff_ci(base, cur, n_boot=300, seed=9) == paired_bootstrap_diff_ci(
            base, cur, n_boot=300, seed=9
        )

    def test_bad_input(self):
        with pytest.raises(ValueError, match="same queries"):
            paired_bootstrap_diff_ci(np.ones(4, bool), np.ones(5, bool))
        with pytest.raises(ValueError, match="baseline is empty"):
            paired_bootstrap_diff_ci(np.ones(0, bool), np.ones(0, bool))
        with pytest.raises(ValueError, match="level"):
            paired_bootstrap_diff_ci(np.ones(4, bool), np.ones(4, bool), level=0.0)


class TestMany:
    def test_shape_and_rows_equal_single(self):
        # Cardinality (L, n) -> (L, 2), and row l == bootstrap_ci(row l) for one seed.
        x = np.random.default_rng(6).random((5, 150)) < np.linspace(0.9, 0.3, 5)[:, None]
        cis = paired_bootstrap_ci_many(x, n_boot=400, seed=11)
        assert cis.shape == (5, 2)
        for row, ci in zip(x, cis, strict=True):
            assert bootstrap_ci(row, n_boot=400, seed=11) == tuple(ci)
        assert np.all(cis[:, 0] <= cis[:, 1])

    def test_deterministic(self):
        x = np.random.default_rng(7).random((3, 80)) < 0.5
        np.testing.assert_array_equal(
            paired_bootstrap_ci_many(x, seed=2), paired_bootstrap_ci_many(x, seed=2)
        )

    @pytest.mark.parametrize(
        ("outcomes", "match"),
        [
            (np.ones(5, bool), "2-D"),
            (np.ones((0, 5), bool), "no rows"),
            (np.ones((3, 0), bool), "no queries"),
            (np.full((2, 3), 3), "0/1"),
        ],
    )
    def test_bad_input(self, outcomes, match):
        with pytest.raises(ValueError, match=match):
            paired_bootstrap_ci_many(outcomes)
