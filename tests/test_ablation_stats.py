"""dexbench.evaluation.ablation_stats against hand-computed cases."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy import stats

from dexbench.evaluation.ablation_stats import (
    Comparison,
    Correlation,
    Estimate,
    _rank_corr_rows,
    arm_table,
    paired_difference,
    spearman_ci,
    two_level_bootstrap,
    two_level_replicates,
)

#: Seed rows all-0, all-1, all-1 (3 seeds × 20 episodes): seeds differ as much as they can.
SPLIT = np.array([[0.0] * 20, [1.0] * 20, [1.0] * 20])


def percentile_ci(means: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    a = (1 - level) / 2
    lo, hi = np.quantile(means, [a, 1 - a])
    return float(lo), float(hi)


# --- two_level_bootstrap ---------------------------------------------------------------------

@pytest.mark.parametrize("value", [0.0, 1.0, 0.1, 0.7])
def test_constant_values_give_that_mean_and_a_zero_width_interval(value):
    est = two_level_bootstrap(np.full((3, 20), value))
    assert (est.mean, est.lo, est.hi) == (value, value, value)
    assert est.half_width == 0.0
    assert (est.n_seeds, est.n_episodes) == (3, 20)


def test_one_seed_is_the_ordinary_one_level_bootstrap_of_its_row():
    row = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 1, 0, 1, 1, 0, 1, 1, 1, 0], dtype=float)
    est = two_level_bootstrap(row[None, :], n_boot=4000, seed=7)
    # By hand: resample the 20 episodes with replacement, 4000 times, the same generator.
    idx = np.random.default_rng(7).integers(0, 20, size=(4000, 20))
    lo, hi = percentile_ci(row[idx].mean(axis=1))
    assert est.mean == pytest.approx(row.mean())
    assert (est.lo, est.hi) == pytest.approx((lo, hi))
    assert est.lo < est.mean < est.hi


def test_interval_is_ordered_deterministic_for_a_seed_and_changes_with_it():
    rng = np.random.default_rng(3)
    values = (rng.random((4, 25)) < [[0.2], [0.5], [0.6], [0.9]]).astype(float)
    est = two_level_bootstrap(values, seed=0)
    assert est.lo <= est.mean <= est.hi
    assert est == two_level_bootstrap(values, seed=0)
    other = two_level_bootstrap(values, seed=1)
    assert other.mean == est.mean and (other.lo, other.hi) != (est.lo, est.hi)


def test_split_seeds_give_the_hand_computed_interval_0_to_1():
    # Rows are constant, so a replicate's mean is (#all-1 seeds drawn) / 3: P(0) = 1/27 = 3.7%
    # and P(1) = 8/27 = 30%, both above 2.5%, so the 95% interval is exactly [0, 1].
    est = two_level_bootstrap(SPLIT)
    assert est.mean == pytest.approx(2 / 3)
    assert (est.lo, est.hi) == (0.0, 1.0)


def test_two_level_interval_is_wider_than_a_pooled_one_level_bootstrap():
    est = two_level_bootstrap(SPLIT)
    flat = SPLIT.ravel()
    idx = np.random.default_rng(0).integers(0, flat.size, size=(4000, flat.size))
    lo, hi = percentile_ci(flat[idx].mean(axis=1))
    # Pooled: binomial-like, sd = sqrt(2/9/60) = 0.061, so about [0.55, 0.78].
    assert hi - lo < 0.3
    assert est.hi - est.lo > 2 * (hi - lo)


def test_replicate_variance_matches_the_hand_computed_two_level_variance():
    # values [[0, 1], [1, 1]]: seed means 0.5 and 1 (population variance 1/16), within-seed
    # variances 1/4 and 0 (mean 1/8). Var(replicate mean) = (1/S)(1/16 + (1/8)/E) = 1/16.
    reps = two_level_replicates(np.array([[0.0, 1.0], [1.0, 1.0]]), n_boot=200_000, seed=0)
    assert reps.mean() == pytest.approx(0.75, abs=0.003)
    assert reps.var() == pytest.approx(1 / 16, rel=0.03)


def test_two_level_bootstrap_is_vectorised_and_fast():
    values = (np.random.default_rng(0).random((3, 20)) < 0.5).astype(float)
    two_level_bootstrap(values)
    t = time.perf_counter()
    two_level_bootstrap(values, n_boot=4000)
    assert time.perf_counter() - t < 0.25


def test_batches_give_the_same_replicates_count_and_range():
    values = np.random.default_rng(1).random((8, 300))
    reps = two_level_replicates(values, n_boot=1000, seed=0)  # 2400 cells: several batches
    assert reps.shape == (1000,) and np.isfinite(reps).all()
    assert values.min() <= reps.min() and reps.max() <= values.max()


def test_estimate_text():
    est = Estimate(0.42, 0.30, 0.55, 3, 20)
    assert est.text() == "0.42 [0.30, 0.55] (n = 3 seeds × 20 episodes)"
    assert est.half_width == pytest.approx(0.125)
    assert Estimate(1.0, 1.0, 1.0, 1, 1).text() == "1.00 [1.00, 1.00] (n = 1 seed × 1 episode)"


@pytest.mark.parametrize("bad, words", [
    (np.array([[0.0, np.nan, 1.0]]), ["NaN", "seed 0, episode 1", "impute"]),
    (np.zeros((0, 20)), ["empty", "(0, 20)"]),
    (np.zeros(20), ["2-D", "(20,)", "values[None, :]"]),
])
def test_bad_values_raise_naming_the_problem(bad, words):
    with pytest.raises(ValueError) as err:
        two_level_bootstrap(bad)
    for w in words:
        assert w in str(err.value)


def test_bad_bootstrap_settings_raise():
    with pytest.raises(ValueError, match="n_boot"):
        two_level_bootstrap(SPLIT, n_boot=0)
    with pytest.raises(ValueError, match="level"):
        two_level_bootstrap(SPLIT, level=95)


# --- paired_difference -----------------------------------------------------------------------

def test_identical_arms_differ_by_exactly_zero_and_are_not_distinguishable():
    a = (np.random.default_rng(0).random((3, 20)) < 0.5).astype(float)
    cmp = paired_difference(a, a.copy())
    assert (cmp.difference.mean, cmp.difference.lo, cmp.difference.hi) == (0.0, 0.0, 0.0)
    assert not cmp.distinguishable
    assert cmp.text().endswith("not distinguishable")


def test_all_success_against_all_failure_is_1_and_distinguishable():
    cmp = paired_difference(np.ones((3, 20)), np.zeros((3, 20)))
    assert (cmp.difference.mean, cmp.difference.lo, cmp.difference.hi) == (1.0, 1.0, 1.0)
    assert cmp.distinguishable
    assert cmp.text() == "+1.00 [+1.00, +1.00] (n = 3 seeds × 20 episodes), distinguishable"


def test_pairing_cancels_shared_seed_effects():
    # Both arms share large per-seed effects; a is b plus 0.05 and small per-cell noise.
    rng = np.random.default_rng(0)
    effect = np.array([0.1, 0.9, 0.2, 0.8, 0.5])[:, None]
    b = effect + 0.02 * rng.standard_normal((5, 30))
    a = effect + 0.05 + 0.02 * rng.standard_normal((5, 30))
    paired = paired_difference(a, b)
    # Unpaired: two independent two-level bootstraps, the difference of their replicates.
    lo, hi = percentile_ci(two_level_replicates(a, seed=1) - two_level_replicates(b, seed=2))
    assert paired.distinguishable and paired.difference.mean == pytest.approx(0.05, abs=0.01)
    assert lo < 0 < hi  # unpaired, the seed effects swamp the 0.05
    assert paired.difference.hi - paired.difference.lo < 0.1 * (hi - lo)


def test_paired_difference_shape_mismatch_names_both_shapes():
    with pytest.raises(ValueError, match=r"a has shape \(3, 20\), b has shape \(3, 19\)"):
        paired_difference(np.zeros((3, 20)), np.zeros((3, 19)))
    with pytest.raises(ValueError, match="b has 1 NaN"):
        paired_difference(np.zeros((1, 2)), np.array([[0.0, np.nan]]))


def test_comparison_text_says_not_distinguishable_when_the_interval_contains_0():
    cmp = Comparison(Estimate(0.05, -0.02, 0.12, 3, 20), False)
    assert cmp.text() == "+0.05 [-0.02, +0.12] (n = 3 seeds × 20 episodes), not distinguishable"
    assert not paired_difference(SPLIT, SPLIT[::-1]).distinguishable


# --- spearman_ci -----------------------------------------------------------------------------

def test_spearman_hand_computed_example():
    # Ranks of returns 1..5; success [0, 0, 1, 0, 1] ranks [2, 2, 4.5, 2, 4.5] (ties averaged).
    # Centred: x [-2, -1, 0, 1, 2], y [-1, -1, 1.5, -1, 1.5]; sum xy = 5, sum x² = 10,
    # sum y² = 7.5, so ρ = 5 / sqrt(75) = 1 / sqrt(3).
    returns = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    success = np.array([0.0, 0.0, 1.0, 0.0, 1.0])
    corr = spearman_ci(returns, success)
    assert corr.rho == pytest.approx(1 / math.sqrt(3))
    assert corr.rho == pytest.approx(stats.spearmanr(returns, success).statistic)
    assert corr.n == 5 and corr.reason == ""
    assert corr.lo <= corr.rho <= corr.hi


def test_spearman_interval_over_60_episodes_and_its_text():
    rng = np.random.default_rng(0)
    returns = rng.standard_normal(60)
    success = (returns + rng.standard_normal(60) > 0).astype(float)
    corr = spearman_ci(returns, success)
    assert corr.rho == pytest.approx(stats.spearmanr(returns, success).statistic)
    assert -1 <= corr.lo < corr.rho < corr.hi <= 1 and corr.n == 60
    assert corr.text() == f"ρ = {corr.rho:.2f} [{corr.lo:.2f}, {corr.hi:.2f}], n = 60"
    assert corr == spearman_ci(returns, success)


def test_vectorised_rank_correlation_equals_scipy_row_by_row():
    rng = np.random.default_rng(0)
    x = rng.integers(0, 5, size=(50, 12)).astype(float)  # ties
    y = (rng.random((50, 12)) < 0.5).astype(float)
    rho = _rank_corr_rows(x, y)
    for i in range(50):
        if np.ptp(x[i]) == 0 or np.ptp(y[i]) == 0:
            assert np.isnan(rho[i])
        else:
            assert rho[i] == pytest.approx(stats.spearmanr(x[i], y[i]).statistic)


def test_spearman_undefined_when_success_never_varies():
    corr = spearman_ci(np.arange(60.0), np.zeros(60))
    assert math.isnan(corr.rho) and math.isnan(corr.lo) and math.isnan(corr.hi)
    assert corr.reason == "undefined: success is 0 in every one of the 60 episodes"
    assert corr.text() == corr.reason and corr.n == 60


def test_spearman_undefined_for_constant_return_and_for_fewer_than_3_episodes():
    assert "return is 2 in every one of the 4" in spearman_ci(np.full(4, 2.0), np.array([0, 1, 0, 1])).reason
    short = spearman_ci(np.array([1.0, 2.0]), np.array([0.0, 1.0]))
    assert math.isnan(short.rho) and "2 episode(s)" in short.reason and short.n == 2


def test_spearman_no_interval_when_most_resamples_are_constant():
    # returns [0, 0, 0, 0, 1], success [1, 0, 0, 0, 0]: a resample varies in both only if it
    # draws episodes 0 and 4, P = 1 - 2(4/5)^5 + (3/5)^5 = 0.42, so ~58% are dropped.
    # ρ by hand: centred ranks x [-.5, -.5, -.5, -.5, 2], y [2, -.5, -.5, -.5, -.5]: -1.25 / 5.
    corr = spearman_ci(np.array([0.0, 0, 0, 0, 1]), np.array([1.0, 0, 0, 0, 0]))
    assert corr.rho == pytest.approx(-0.25)
    assert math.isnan(corr.lo) and math.isnan(corr.hi)
    assert corr.n_dropped > 2000 and "more than half" in corr.reason
    assert corr.text().startswith("ρ = -0.25, n = 5; no interval:")


def test_spearman_drops_constant_resamples_but_keeps_an_interval_when_few_are():
    returns = np.arange(30.0)
    success = np.zeros(30)
    success[[3, 20]] = 1.0  # P(no success in a resample) = (28/30)^30 = 13%
    corr = spearman_ci(returns, success)
    assert 0 < corr.n_dropped < 2000 and np.isfinite([corr.lo, corr.hi]).all()


@pytest.mark.parametrize("returns, success, words", [
    (np.zeros(5), np.zeros(4), ["same length", "(5,)", "(4,)"]),
    (np.zeros((2, 3)), np.zeros((2, 3)), ["1-D"]),
    (np.array([]), np.array([]), ["empty"]),
    (np.array([1.0, np.nan, 2.0]), np.array([0.0, 1.0, 1.0]), ["returns has 1 NaN"]),
])
def test_spearman_bad_input_raises_naming_the_problem(returns, success, words):
    with pytest.raises(ValueError) as err:
        spearman_ci(returns, success)
    for w in words:
        assert w in str(err.value)


def test_correlation_text():
    assert Correlation(0.31, 0.05, 0.52, 60).text() == "ρ = 0.31 [0.05, 0.52], n = 60"


# --- arm_table -------------------------------------------------------------------------------

def table_rows(lines: list[str]) -> list[str]:
    """The body rows of the tables (not their header or separator lines)."""
    return [ln for ln in lines if ln.startswith("| ") and "CI] |" not in ln]


def test_arm_table_with_a_baseline():
    arms = {"dense": SPLIT, "sparse": np.zeros((3, 20)), "shaped": np.ones((3, 20)),
            "copy": SPLIT.copy()}
    lines = arm_table(arms, baseline="dense")
    rows = table_rows(lines)
    assert len(rows) == 4 + 3  # one per arm, then sparse−shaped, sparse−copy, shaped−copy
    for row in rows:  # every estimate and difference shows its n
        cells = [c for c in row.strip("|").split("|")[1:] if c.strip() != "baseline"]
        assert all("(n = 3 seeds × 20 episodes)" in c for c in cells), row
    by_arm = {r.split("|")[1].strip(): r for r in rows}
    assert by_arm["dense"].endswith("| baseline |")
    assert "+0.00 [+0.00, +0.00]" in by_arm["copy"] and "not distinguishable" in by_arm["copy"]
    assert by_arm["sparse"].count("not distinguishable") == 1  # 0 − SPLIT: [-1, 0] contains 0
    assert by_arm["sparse − shaped"].endswith("-1.00 [-1.00, -1.00] (n = 3 seeds × 20 episodes), "
                                              "distinguishable |")
    assert "| dense − " not in "\n".join(lines)


def test_arm_table_without_a_baseline_compares_every_pair():
    arms = {"a": np.ones((2, 5)), "b": np.zeros((2, 5)), "c": np.full((2, 5), 0.5)}
    rows = table_rows(arm_table(arms, baseline=None, n_boot=200))
    assert len(rows) == 3 + 3
    assert all("n = 2 seeds × 5 episodes" in r for r in rows)
    assert rows[0] == "| a | 1.00 [1.00, 1.00] (n = 2 seeds × 5 episodes) |"


def test_arm_table_says_when_the_baseline_is_missing():
    lines = arm_table({"a": np.ones((2, 5)), "b": np.zeros((2, 5))}, baseline="dense")
    assert any("'dense' is not among the arms" in ln for ln in lines)
    assert len(table_rows(lines)) == 2 + 1


def test_arm_table_rejects_unpaired_arms_naming_each_shape():
    with pytest.raises(ValueError, match=r"'a': \(3, 20\), 'b': \(2, 20\)"):
        arm_table({"a": np.zeros((3, 20)), "b": np.zeros((2, 20))}, baseline="a")
    with pytest.raises(ValueError, match="at least one arm"):
        arm_table({}, baseline=None)
