"""Chi-square consistency bounds for NEES and NIS, with correlation taken into account.

If a filter is consistent, each NEES (or NIS) sample is chi-square distributed with ``dof``
degrees of freedom, so the mean of ``N`` independent samples times ``N`` is chi-square with
``N * dof`` degrees of freedom, and the two-sided 95 % bounds of the mean are
``chi2.ppf([0.025, 0.975], N * dof) / N`` (Bar-Shalom, Li, Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, ch. 5.4).

Samples of one run are not independent: a filter's error at 30 Hz changes slowly.  Using all
``N`` samples as if independent would make the bounds far too narrow.  :func:`effective_sample_size`
estimates how many independent samples the series is worth, ``N_eff = N / tau``, from its
integrated autocorrelation time ``tau`` (Geyer's initial positive sequence estimator: sums of
adjacent autocorrelation pairs are added while they stay positive).  The bounds then use
``N_eff`` in place of ``N``; the mean itself uses every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError

__all__ = [
    "ConsistencyTest",
    "chi_square_mean_bounds",
    "consistency_test",
    "effective_sample_size",
    "integrated_autocorrelation_time",
]

FloatArray = npt.NDArray[np.float64]


def chi_square_mean_bounds(n: float, dof: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the mean of ``n`` independent chi-square(``dof``) samples.

    ``n`` may be fractional (an effective sample size).

    Raises:
        DataError: for ``n <= 0``, ``dof < 1`` or a confidence outside (0, 1).
    """
    from scipy.stats import chi2

    if not (math.isfinite(n) and n > 0.0):
        raise DataError(f"The number of samples must be > 0. Got {n!r}.")
    if dof < 1:
        raise DataError(f"The degrees of freedom must be >= 1. Got {dof!r}.")
    if not 0.0 < confidence < 1.0:
        raise DataError(f"The confidence must be in (0, 1). Got {confidence!r}.")
    tail = (1.0 - confidence) / 2.0
    lower, upper = chi2.ppf([tail, 1.0 - tail], n * dof)
    return float(lower) / n, float(upper) / n


def integrated_autocorrelation_time(series: npt.ArrayLike) -> float:
    """``tau = 1 + 2 * sum of autocorrelations`` (>= 1) by Geyer's initial positive sequence.

    A white series gives about 1; a slowly varying one much more.

    Raises:
        DataError: for fewer than 2 samples or a non-finite value.
    """
    x = np.asarray(series, dtype=np.float64).ravel()
    n = x.shape[0]
    if n < 2:
        raise DataError(f"An autocorrelation needs at least 2 samples. Got {n}.")
    if not np.all(np.isfinite(x)):
        raise DataError("An autocorrelation needs finite samples; the series has NaN or inf.")
    centred = x - x.mean()
    variance = float(centred @ centred) / n
    if variance <= 0.0:
        return 1.0
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(centred, size)
    acov = np.fft.irfft(spectrum * np.conj(spectrum), size)[:n] / n
    rho = acov / acov[0]
    tau = -1.0
    for m in range(n // 2):
        pair = float(rho[2 * m] + rho[2 * m + 1])
        if pair <= 0.0:
            break
        tau += 2.0 * pair
    return max(1.0, tau)


def effective_sample_size(series: npt.ArrayLike) -> float:
    """``N / tau``: how many independent samples a correlated series is worth."""
    x = np.asarray(series, dtype=np.float64).ravel()
    return float(x.shape[0]) / integrated_autocorrelation_time(x)


@dataclass(frozen=True)
class ConsistencyTest:
    """Mean NEES/NIS against its chi-square bounds."""

    mean: float
    dof: int
    samples: int
    effective_samples: float
    lower: float
    upper: float
    confidence: float

    @property
    def within(self) -> bool:
        return self.lower <= self.mean <= self.upper

    @property
    def verdict(self) -> str:
        if self.within:
            return "consistent"
        return "overconfident" if self.mean > self.upper else "underconfident"


def consistency_test(
    values: npt.ArrayLike, dof: int, *, confidence: float = 0.95, correlated: bool = True
) -> ConsistencyTest:
    """Test the mean of NEES or NIS ``values`` (each chi-square(``dof``) if consistent).

    With ``correlated`` (a time series of one run) the bounds use :func:`effective_sample_size`;
    without it (independent samples, e.g. Monte Carlo runs) they use the sample count.

    Raises:
        DataError: for an empty or non-finite series.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.shape[0] == 0:
        raise DataError("A consistency test needs at least one sample.")
    if not np.all(np.isfinite(x)):
        raise DataError("A consistency test needs finite values; the series has NaN or inf.")
    n_eff = effective_sample_size(x) if correlated and x.shape[0] > 1 else float(x.shape[0])
    lower, upper = chi_square_mean_bounds(n_eff, dof, confidence)
    return ConsistencyTest(
        mean=float(x.mean()),
        dof=dof,
        samples=int(x.shape[0]),
        effective_samples=n_eff,
        lower=lower,
        upper=upper,
        confidence=confidence,
    )
