"""Statistics of the studies: mean +- s.e.m., Welch's t, Mann-Whitney, Fisher, bootstrap intervals.

The paper reports Student's t with 38 degrees of freedom (20 runs per network,
``n1 + n2 - 2``). :func:`welch_ttest` gives Welch's test (unequal variances, the
Welch-Satterthwaite df), the one this study uses, together with Student's t and its
df so that both can be set beside the paper's numbers.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats


def mean_sem(values) -> tuple[float, float]:
    """Mean and standard error of the mean (ddof = 1) of the finite values; NaN if none."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    sem = float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(np.mean(x)), sem


@dataclass(frozen=True)
class TTest:
    """Welch's and Student's two-sample t-tests of ``a`` against ``b``."""

    t: float  #: Welch's t (positive when mean(a) > mean(b))
    df: float  #: Welch-Satterthwaite degrees of freedom
    p: float  #: two-sided p-value of Welch's test
    t_student: float
    df_student: int  #: n_a + n_b - 2, the paper's t(38)
    p_student: float
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def paper_style(self) -> str:
        """``t(38) = 4.692, p < 0.001 [Welch t(31.2) = 4.692]``-like text."""
        return (
            f"t({self.df_student}) = {self.t_student:.3f}, p {p_text(self.p_student)} "
            f"[Welch: t({self.df:.1f}) = {self.t:.3f}, p {p_text(self.p)}]"
        )


def p_text(p: float) -> str:
    """``= 0.042``, ``< 0.001`` or ``= n/a``: a p-value as the reports write it."""
    if not np.isfinite(p):
        return "= n/a"
    return "< 0.001" if p < 0.001 else f"= {p:.3f}"


def welch_df(a, b) -> float:
    """Welch-Satterthwaite degrees of freedom."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    va, vb = np.var(a, ddof=1) / a.size, np.var(b, ddof=1) / b.size
    if va + vb == 0:
        return float("nan")
    return float((va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)))


def welch_ttest(a, b) -> TTest:
    """Welch's t-test (``scipy.stats.ttest_ind(equal_var=False)``) plus Student's, on finite values."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        nan = float("nan")
        return TTest(
            nan,
            nan,
            nan,
            nan,
            int(a.size + b.size - 2),
            nan,
            int(a.size),
            int(b.size),
            float(np.mean(a)) if a.size else nan,
            float(np.mean(b)) if b.size else nan,
        )
    # a constant group (every seed at success 1.0, say) is well defined for both tests; scipy warns anyway
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
        welch = stats.ttest_ind(a, b, equal_var=False)
        student = stats.ttest_ind(a, b, equal_var=True)
    return TTest(
        t=float(welch.statistic),
        df=welch_df(a, b),
        p=float(welch.pvalue),
        t_student=float(student.statistic),
        df_student=int(a.size + b.size - 2),
        p_student=float(student.pvalue),
        n_a=int(a.size),
        n_b=int(b.size),
        mean_a=float(a.mean()),
        mean_b=float(b.mean()),
    )


def mann_whitney_p(a, b) -> float:
    """Two-sided Mann-Whitney U p-value of ``a`` against ``b`` (finite values; NaN below 2 per group).

    Beside Welch's test wherever one policy can decide a mean: it compares ranks, so a few seeds
    that fall into the same poor policy move it no more than any other seeds that do worse.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan")
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def binomial_ci(successes: int, n: int) -> tuple[float, float]:
    """Exact (Clopper-Pearson) 95 % interval of a success fraction ``successes / n``."""
    ci = stats.binomtest(successes, n).proportion_ci(method="exact")
    return float(ci.low), float(ci.high)


def fisher_p(successes_a: int, n_a: int, successes_b: int, n_b: int) -> float:
    """Two-sided p of Fisher's exact test of two success counts (``k`` of ``n`` seeds learn, say)."""
    table = [[successes_a, n_a - successes_a], [successes_b, n_b - successes_b]]
    return float(stats.fisher_exact(table).pvalue)


def bootstrap_difference_ci(
    a, b, n_resamples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """95 % percentile bootstrap interval of ``mean(a) - mean(b)`` (``scipy.stats.bootstrap``,
    the two samples resampled independently); NaNs if either sample has fewer than 2 values."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    res = stats.bootstrap(
        (a, b),
        lambda x, y, axis=-1: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        random_state=np.random.default_rng(seed),
        vectorized=True,
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def bootstrap_mean_ci(values: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean over seeds. Unlike a t-interval it stays
    inside the values' range (a success rate's band stays in [0, 1], test steps stay positive)."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return float(values.mean()), float(values.mean())
    means = np.random.default_rng(seed).choice(values, size=(n_boot, values.size)).mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)
