"""Statistics for a reward-ablation study: episodes nested in training seeds, arms paired.

The design unit is an evaluation episode nested in a training seed. One *arm* (one (task, reward)
pair) is a 2-D array ``success[s, e]``: ``s`` the training-seed index, ``e`` the evaluation
start-seed index. Every arm of a task shares the same training seeds and evaluation seeds, so
cell ``(s, e)`` of two arms is the same (seed, start state): a *paired* design.

- `two_level_bootstrap`: the mean over all cells, with a percentile interval from the two-level
  (hierarchical) bootstrap — resample training seeds, then episodes within each drawn seed
  (Davison & Hinkley 1997, *Bootstrap Methods and their Application*, §3.8). Training seeds are
  the outer level because they are the dominant source of variation in RL results; pooling every
  cell into one flat resample treats S × E episodes as independent and gives intervals that are
  too narrow (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice").
- `paired_difference`: a − b on the same cells, the same bootstrap applied to the per-cell
  differences (so both arms get the same resampled indices, which is what pairing means).
- `spearman_ci`: Spearman's ρ between per-episode return and success, with a percentile
  bootstrap over episodes.
- `arm_table`: Markdown tables of the arms, their differences from a baseline, and every pairwise
  difference of the other arms.

Caveats, stated here once: a percentile interval from S training seeds can only be as good as S
seeds allow (with S = 3 there are only 10 distinct multisets of seeds), so read it as a rough
band, not an exact coverage guarantee. When every cell agrees (all 1, or a − b the same in every
cell) the interval has zero width. "Distinguishable" means the interval excludes 0; it is not
corrected for multiple comparisons, and a table of k arms makes k(k − 1)/2 of them.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: Resampled values held at once (bounds memory for large arms); replicates are drawn in batches.
_BATCH_ELEMENTS = 1 << 20


@dataclass(frozen=True)
class Estimate:
    """A mean over ``n_seeds`` × ``n_episodes`` cells and its bootstrap interval [lo, hi]."""

    mean: float
    lo: float
    hi: float
    n_seeds: int
    n_episodes: int
    level: float = 0.95

    @property
    def half_width(self) -> float:
        """Half the interval's width, (hi − lo) / 2."""
        return (self.hi - self.lo) / 2.0

    def n_text(self) -> str:
        """``n = 3 seeds × 20 episodes``."""
        seeds = "seed" if self.n_seeds == 1 else "seeds"
        episodes = "episode" if self.n_episodes == 1 else "episodes"
        return f"n = {self.n_seeds} {seeds} × {self.n_episodes} {episodes}"

    def text(self, signed: bool = False) -> str:
        """``0.42 [0.30, 0.55] (n = 3 seeds × 20 episodes)`` (``signed``: +/− on every number)."""
        f = "{:+.2f}" if signed else "{:.2f}"
        return f"{f.format(self.mean)} [{f.format(self.lo)}, {f.format(self.hi)}] ({self.n_text()})"


@dataclass(frozen=True)
class Comparison:
    """The paired difference a − b (`Estimate` of the per-cell differences); ``distinguishable``
    when its interval excludes 0."""

    difference: Estimate
    distinguishable: bool

    def text(self) -> str:
        """``+0.25 [+0.10, +0.40] (n = 3 seeds × 20 episodes), distinguishable`` or ``..., not
        distinguishable`` when the interval contains 0."""
        verdict = "distinguishable" if self.distinguishable else "not distinguishable"
        return f"{self.difference.text(signed=True)}, {verdict}"


@dataclass(frozen=True)
class Correlation:
    """Spearman's ρ over ``n`` episodes and its bootstrap interval; ``reason`` says why ρ or the
    interval is NaN ("" when both are defined). ``n_dropped``: resamples left out because one
    variable was constant in them."""

    rho: float
    lo: float
    hi: float
    n: int
    reason: str = ""
    n_dropped: int = 0

    def text(self) -> str:
        """``ρ = 0.31 [0.05, 0.52], n = 60``, or the reason when ρ or its interval is undefined."""
        if np.isnan(self.rho):
            return self.reason
        if np.isnan(self.lo):
            return f"ρ = {self.rho:.2f}, n = {self.n}; {self.reason}"
        return f"ρ = {self.rho:.2f} [{self.lo:.2f}, {self.hi:.2f}], n = {self.n}"


def _cells(values: np.ndarray, name: str = "values") -> np.ndarray:
    """``values`` as a finite 2-D float array [seed, episode], or a ValueError naming the fix."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D [training seed, evaluation episode], got shape "
                         f"{arr.shape}; one seed's episodes are values[None, :]")
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape}): need at least one training seed "
                         "and one evaluation episode")
    bad = ~np.isfinite(arr)
    if bad.any():
        s, e = np.argwhere(bad)[0]
        raise ValueError(f"{name} has {int(bad.sum())} NaN/inf cell(s) (first at seed {s}, episode "
                         f"{e}): drop or impute them before calling (e.g. score a failed episode "
                         "as success 0)")
    return arr


def _check_boot(n_boot: int, level: float) -> None:
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")


def _batches(n_boot: int, per_replicate: int) -> Iterator[slice]:
    """Slices of the replicates, each holding at most ~`_BATCH_ELEMENTS` resampled values."""
    step = max(1, _BATCH_ELEMENTS // max(1, per_replicate))
    for start in range(0, n_boot, step):
        yield slice(start, min(start + step, n_boot))


def two_level_replicates(values: np.ndarray, n_boot: int = 4000, seed: int = 0) -> np.ndarray:
    """The ``n_boot`` two-level bootstrap means of ``values[s, e]`` (vectorised, in batches).

    Each replicate draws S training-seed indices with replacement, then for each drawn seed E
    episode indices with replacement from that seed's row, and takes the mean of the S × E drawn
    cells (Davison & Hinkley 1997, §3.8). Per batch the generator draws the seed indices, shape
    (b, S), then the episode indices, shape (b, S, E). With S = 1 the seed draw is always row 0
    (and numpy draws no random bits for it), so this is exactly the ordinary one-level bootstrap
    of that row's mean — and the interval says nothing about seed-to-seed variation.
    """
    arr = _cells(values)
    _check_boot(n_boot, 0.95)
    n_s, n_e = arr.shape
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot, dtype=np.float64)
    for batch in _batches(n_boot, n_s * n_e):
        b = batch.stop - batch.start
        si = rng.integers(0, n_s, size=(b, n_s))
        ei = rng.integers(0, n_e, size=(b, n_s, n_e))
        means[batch] = arr[si[:, :, None], ei].mean(axis=(1, 2))
    return means


def two_level_bootstrap(values: np.ndarray, n_boot: int = 4000, seed: int = 0,
                        level: float = 0.95) -> Estimate:
    """Mean of ``values[s, e]`` over all cells, with a ``level`` percentile interval: the
    (1 − level)/2 and (1 + level)/2 quantiles of `two_level_replicates` (two-level bootstrap:
    resample clusters — training seeds — then units within clusters — episodes; Davison & Hinkley
    1997, §3.8). Every row has E episodes, so the mean over cells is also the mean of seed means.

    S = 1: only episodes resample (see `two_level_replicates`). Constant values: mean = that value
    and a zero-width interval. NaN/inf, an empty or non-2-D array: ValueError.
    """
    arr = _cells(values)
    _check_boot(n_boot, level)
    n_s, n_e = arr.shape
    lo_v, hi_v = float(arr.min()), float(arr.max())
    if lo_v == hi_v:
        return Estimate(lo_v, lo_v, lo_v, n_s, n_e, level)
    means = two_level_replicates(arr, n_boot, seed)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    mean = float(arr.mean())
    # Rounding in the resampled means may put an edge a hair outside the observed range.
    return Estimate(mean, float(max(lo, lo_v)), float(min(hi, hi_v)), n_s, n_e, level)


def paired_difference(a: np.ndarray, b: np.ndarray, n_boot: int = 4000, seed: int = 0,
                      level: float = 0.95) -> Comparison:
    """The difference a − b of two arms on the same (seed, episode) cells: `two_level_bootstrap`
    of the per-cell differences ``a[s, e] − b[s, e]``, so both arms get the same resampled seeds
    and episodes (the paired bootstrap; a seed that is good for both arms cancels out).
    ``distinguishable`` when the interval excludes 0. Shapes must match (ValueError naming them).
    """
    a_arr, b_arr = _cells(a, "a"), _cells(b, "b")
    if a_arr.shape != b_arr.shape:
        raise ValueError(f"paired arms need the same [seed, episode] cells: a has shape "
                         f"{a_arr.shape}, b has shape {b_arr.shape}")
    diff = two_level_bootstrap(a_arr - b_arr, n_boot, seed, level)
    return Comparison(diff, bool(diff.lo > 0.0 or diff.hi < 0.0))


def _rank_corr_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's ρ of each row pair of ``x`` and ``y`` (b, n): the Pearson correlation of their
    average ranks (scipy.stats.spearmanr's definition); NaN for a row where either is constant."""
    rx = stats.rankdata(x, axis=1)
    ry = stats.rankdata(y, axis=1)
    rx -= rx.mean(axis=1, keepdims=True)
    ry -= ry.mean(axis=1, keepdims=True)
    den = np.sqrt((rx * rx).sum(axis=1) * (ry * ry).sum(axis=1))
    const = (np.ptp(x, axis=1) == 0) | (np.ptp(y, axis=1) == 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (rx * ry).sum(axis=1) / den
    rho[const] = np.nan
    return np.clip(rho, -1.0, 1.0)


def _undefined_reason(x: np.ndarray, y: np.ndarray) -> str:
    """Why Spearman's ρ of ``x`` (return) and ``y`` (success) is undefined, "" when it is not."""
    n = x.size
    if n < 3:
        return f"undefined: {n} episode(s), Spearman's ρ needs at least 3"
    parts = [f"{name} is {v[0]:g} in every one of the {n} episodes"
             for name, v in (("success", y), ("return", x)) if np.ptp(v) == 0]
    return "undefined: " + " and ".join(parts) if parts else ""


def spearman_ci(returns: np.ndarray, success: np.ndarray, n_boot: int = 4000, seed: int = 0,
                level: float = 0.95) -> Correlation:
    """Spearman's ρ between per-episode return and success (scipy.stats.spearmanr: the Pearson
    correlation of the average ranks, ties sharing their mean rank), with a ``level`` percentile
    bootstrap interval over episodes (each replicate resamples the n episode indices with
    replacement, the same indices for both variables).

    Undefined (ρ, lo, hi NaN and ``reason`` says why): n < 3, or either variable constant.
    Replicates whose resample is constant in either variable are dropped; if more than half are,
    the interval is NaN and ``reason`` says so. Empty, NaN/inf or mismatched input: ValueError.
    """
    x = np.asarray(returns, dtype=np.float64)
    y = np.asarray(success, dtype=np.float64)
    if x.ndim != 1 or y.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"returns and success must be 1-D arrays of the same length (one value "
                         f"per episode), got shapes {x.shape} and {y.shape}")
    if x.size == 0:
        raise ValueError("returns and success are empty: no episodes to correlate")
    for name, v in (("returns", x), ("success", y)):
        if not np.isfinite(v).all():
            raise ValueError(f"{name} has {int((~np.isfinite(v)).sum())} NaN/inf value(s): drop "
                             "those episodes from both arrays before calling")
    _check_boot(n_boot, level)
    n = x.size
    reason = _undefined_reason(x, y)
    if reason:
        return Correlation(np.nan, np.nan, np.nan, n, reason)
    rho = float(stats.spearmanr(x, y).statistic)
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot, dtype=np.float64)
    for batch in _batches(n_boot, n):
        idx = rng.integers(0, n, size=(batch.stop - batch.start, n))
        reps[batch] = _rank_corr_rows(x[idx], y[idx])
    kept = reps[~np.isnan(reps)]
    dropped = n_boot - kept.size
    if dropped * 2 > n_boot:
        return Correlation(rho, np.nan, np.nan, n, f"no interval: {dropped} of {n_boot} resamples "
                           "had a constant return or success (more than half)", dropped)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(kept, [alpha, 1.0 - alpha])
    return Correlation(rho, float(lo), float(hi), n, "", dropped)


def arm_table(arms: dict[str, np.ndarray], baseline: str | None = None, n_boot: int = 4000,
              seed: int = 0, level: float = 0.95) -> list[str]:
    """Markdown lines: a table with one row per arm (its `two_level_bootstrap` text and, when
    ``baseline`` is given and present, its `paired_difference` from the baseline arm), then a
    table of every pairwise paired difference a − b of the non-baseline arms (a before b in the
    order of ``arms``). Every number shows its n (seeds × episodes). All arms must share one
    [seed, episode] shape (the paired design), else ValueError naming each arm's shape.
    """
    if not arms:
        raise ValueError("arm_table needs at least one arm")
    cells = {str(name).replace("|", "\\|"): _cells(v, f"arm {name!r}") for name, v in arms.items()}
    baseline = None if baseline is None else baseline.replace("|", "\\|")
    if len({v.shape for v in cells.values()}) > 1:
        shapes = ", ".join(f"{k!r}: {v.shape}" for k, v in cells.items())
        raise ValueError(f"arms of a paired design need the same [seed, episode] shape, got {shapes}")
    pct = f"{level:.0%}"
    has_base = baseline is not None and baseline in cells
    lines = [f"| arm | mean [{pct} CI] | − {baseline} [{pct} CI] |" if has_base
             else f"| arm | mean [{pct} CI] |"]
    lines.append("|---|---|---|" if has_base else "|---|---|")
    for name, v in cells.items():
        row = f"| {name} | {two_level_bootstrap(v, n_boot, seed, level).text()} |"
        if has_base:
            diff = ("baseline" if name == baseline
                    else paired_difference(v, cells[baseline], n_boot, seed, level).text())
            row += f" {diff} |"
        lines.append(row)
    if baseline is not None and not has_base:
        lines += ["", f"Baseline {baseline!r} is not among the arms: no differences from it."]
    others = [k for k in cells if k != baseline]
    pairs = [(a, b) for i, a in enumerate(others) for b in others[i + 1:]]
    if pairs:
        lines += ["", f"| a − b | difference [{pct} CI] |", "|---|---|"]
        lines += [f"| {a} − {b} | {paired_difference(cells[a], cells[b], n_boot, seed, level).text()} |"
                  for a, b in pairs]
    lines += ["", "Two-level bootstrap over training seeds, then episodes; differences paired on "
              "the same cells; not distinguishable: the interval contains zero (no "
              "multiplicity correction)."]
    return lines
