"""Early-stopping test of online PICE (seed Section IV-C, Algorithm 2).

After each batch of N_b = 15 impedance updates under the current policy, online
learning of a phase stops when either

1. (only if no safety reset happened in the batch) the confidence interval of
   the slope of a straight-line fit of stage cost against update index lies
   entirely below zero: the cost is decreasing "rigorously"; or
2. the mean stage cost of the batch is below eps_b = 0.043, the stage cost of
   the largest errors tolerated by the target set:
   (1.5/8)^2 + 0.5 (0.03/0.24)^2 = 0.04297 with R_s = diag(1, 0.5).

The 95 % level and eps_b come from the lab's code and the arithmetic above
(pice-parameters.md); the seed prints neither number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

EPS_B = 0.043


@dataclass(frozen=True)
class EarlyStopDecision:
    """Outcome of :func:`early_stop_test`.

    Attributes
    ----------
    stop : bool
        Whether online learning should stop.
    reason : {"slope", "mean", None}
        Which condition fired ("mean" is checked first).
    mean_cost : float
        Mean stage cost of the finite costs of the window.
    slope, ci_low, ci_high : float
        Least-squares slope of cost vs index and its two-sided confidence
        interval (NaN when the slope test was not run).
    n : int
        Number of finite costs used.
    """

    stop: bool
    reason: Literal["slope", "mean"] | None
    mean_cost: float
    slope: float
    ci_low: float
    ci_high: float
    n: int


def early_stop_test(
    costs: ArrayLike,
    eps_b: float = EPS_B,
    confidence: float = 0.95,
    reset_in_window: bool = False,
) -> EarlyStopDecision:
    """Decide whether online learning of one phase stops after a batch.

    Parameters
    ----------
    costs : array_like, shape (n,)
        Stage costs of the window in update order (the last batch). Non-finite
        entries are ignored.
    eps_b : float
        Threshold on the mean stage cost (default 0.043, see module docstring).
    confidence : float
        Level of the two-sided slope interval (default 0.95, inferred).
    reset_in_window : bool
        True if an impedance reset (safety bound hit) happened in the window;
        the seed applies the slope test only to windows without a reset.

    Returns
    -------
    EarlyStopDecision
        The decision and the statistics behind it.
    """
    c = np.asarray(costs, dtype=float)
    c = c[np.isfinite(c)]
    n = int(c.size)
    mean = float(c.mean()) if n else float("nan")
    slope = ci_low = ci_high = float("nan")
    # The slope's standard error needs n - 2 >= 1 degrees of freedom.
    if n >= 3 and not reset_in_window:
        fit = stats.linregress(np.arange(n, dtype=float), c)
        half = stats.t.ppf(0.5 + confidence / 2.0, n - 2) * fit.stderr
        slope, ci_low, ci_high = float(fit.slope), fit.slope - half, fit.slope + half
    if n and mean < eps_b:
        return EarlyStopDecision(True, "mean", mean, slope, ci_low, ci_high, n)
    if ci_high < 0.0:
        return EarlyStopDecision(True, "slope", mean, slope, ci_low, ci_high, n)
    return EarlyStopDecision(False, None, mean, slope, ci_low, ci_high, n)
