"""The interval of a predicted RMS model error, from the parts of its mean square.

The predicted remaining ripple is the square root of a sum of parts: the kept orders' noise,
the content left out, what a data correction may leave. Each part's value in one fit varies
about its expectation, and some are themselves estimates: a kept order's error is a complex
Gaussian (its power an exponential, as variable as its mean), a correction whose constant is off
by a shared factor has one degree of freedom (its square a chi-square of 1), an estimated content
has the spread of its estimate. The sum is approximated by a scaled chi-square of the same mean
and variance (Welch-Satterthwaite), whose quantiles come from the Wilson-Hilferty cube root
normal approximation (no scipy import on the fit path).

Pure functions; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

LEVEL = 0.95  # coverage of the interval


@dataclass(frozen=True)
class ErrorPart:
    """One part of a model's expected mean-square error [effort unit^2], and the variance of
    the value one fit realizes about it, or of its estimate [effort unit^4]."""

    mean_square: float
    variance: float

    @classmethod
    def orders(cls, mean_squares) -> ErrorPart:
        """Independent orders, each a complex Gaussian error of ``mean_squares`` (its power is
        exponential: variance = mean^2)."""
        a = np.asarray(mean_squares, dtype=float)
        return cls(float(a.sum()), float(np.sum(a**2)))

    @classmethod
    def shared(cls, rms: float) -> ErrorPart:
        """An error of 1-sigma ``rms`` that one unknown factor sets everywhere (a constant off by
        its tolerance): its square is a chi-square of one degree of freedom."""
        return cls(rms**2, 2.0 * rms**4)


def rms_interval(parts, level: float = LEVEL) -> tuple[float, float]:
    """The central ``level`` interval of the RMS error whose mean square is the sum of ``parts``."""
    mean = sum(p.mean_square for p in parts)
    variance = sum(p.variance for p in parts)
    if mean <= 0:
        return 0.0, 0.0
    if variance <= 0:
        return math.sqrt(mean), math.sqrt(mean)
    dof = 2.0 * mean**2 / variance
    return tuple(math.sqrt(mean * _chi2_quantile(dof, q) / dof) for q in ((1 - level) / 2, (1 + level) / 2))


def _chi2_quantile(dof: float, q: float) -> float:
    """Wilson-Hilferty: (chi2 / dof)^(1/3) is about normal, mean 1 - 2/(9 dof), variance 2/(9 dof)."""
    z = NormalDist().inv_cdf(q)
    s = 2.0 / (9.0 * dof)
    return dof * max(1.0 - s + z * math.sqrt(s), 0.0) ** 3
