"""Ripple that grows with speed, told from cogging by a second sweep speed.

A sweep measures the effort at one speed, and some of it is no cogging at all: the driver's
dead time (and the back-EMF harmonics) leave a current ripple at 6 and 12 times the electrical
frequency that the current loop cannot reject, growing with speed (about in proportion, below
the loop's bandwidth) and the same in both directions, so the direction average keeps it.
On joint24n22p at 0.5 rad/s it is order 66 = 6 x 11 pole pairs, 1.5 % of the cogging RMS:
most of the model's error. A table played back at standstill or at another speed must not
hold it.

The speed probe (:mod:`mavcal.collect.sweep`) runs one more revolution at a higher speed. At
the orders 6 x and 12 x the pole pairs, the change of each coefficient between the two speeds,
over the same directions, is that ripple's growth; the model keeps the coefficient extrapolated
to standstill, ``c(0) = c(v) - change * v / (v_probe - v)``, with the change shrunk toward zero
by its noise (positive-part James-Stein, ``max(0, 1 - 2 noise / |change|^2)``) so that a change
the noise could make is left alone. Multiples of LCM(slots, poles) are not tested: the
cogging there is large, and how well its inertial term is corrected changes with speed too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .broadband import running_noise
from .spectrum import harmonic_coefficients

SHRINK = 2.0  # the change is kept in proportion max(0, 1 - SHRINK * noise power / its power)


@dataclass(frozen=True)
class SpeedRipple:
    """What the probe showed at each tested order. Efforts are in the data's effort unit;
    complex values are ``amplitude * exp(i phase)`` of ``amplitude cos(k angle + phase)``."""

    orders: tuple[int, ...]
    change: np.ndarray  # complex: probe minus main sweep, directions the probe ran in
    noise_rms: np.ndarray  # RMS of the noise in ``change`` (complex amplitude)
    weight: np.ndarray  # shrinkage of the change, 0..1
    correction: np.ndarray  # complex: what the model at each order loses, weight * change * v / (v_probe - v)
    speed_rad_s: float  # of the sweep the model is fitted to
    probe_speed_rad_s: float

    @property
    def factor(self) -> float:
        """Standstill extrapolation: the change times this is the ripple at the sweep speed."""
        return self.speed_rad_s / (self.probe_speed_rad_s - self.speed_rad_s)

    @property
    def correction_stderr(self) -> np.ndarray:
        """Expected error of each correction [effort unit]: its noise where kept, and the ripple
        that shrinking leaves (the change's power above its noise, times (1 - weight)^2)."""
        noise = self.noise_rms**2
        left = (1.0 - self.weight) ** 2 * np.maximum(np.abs(self.change) ** 2 - noise, 0.0)
        return np.sqrt(self.weight**2 * noise + left) * self.factor

    @property
    def component_stderr(self) -> np.ndarray:
        """``correction_stderr`` per component of the complex coefficient (1/sqrt(2) of it), the
        convention of the harmonics' standard errors: its square is the order's mean square error."""
        return self.correction_stderr / math.sqrt(2.0)

    def as_dict(self) -> dict:
        return {
            "speed_rad_s": self.speed_rad_s,
            "probe_speed_rad_s": self.probe_speed_rad_s,
            "orders": [
                {"order": int(k), "change": float(abs(c)), "noise_rms": float(n), "weight": float(w),
                 "removed": float(abs(r)), "removed_phase_rad": float(np.angle(r))}
                for k, c, n, w, r in zip(self.orders, self.change, self.noise_rms, self.weight, self.correction)
            ],
        }


def speed_ripple(angle_rad: np.ndarray, direction: np.ndarray, effort: np.ndarray,
                 probe_angle_rad: np.ndarray, probe_direction: np.ndarray, probe_effort: np.ndarray,
                 orders: tuple[int, ...], exclude, speed_rad_s: float, probe_speed_rad_s: float) -> SpeedRipple:
    """Compare the main sweep (``angle_rad``, ``direction``, ``effort``: sweep-corrected points)
    with the probe at ``orders``. The noise of the change comes from its spectrum at the nearby
    orders outside ``orders`` and ``exclude`` (the model's selected orders, where the dynamics'
    correction may differ between the speeds)."""
    top = 2 * max(orders)
    change = np.zeros(top + 1, dtype=complex)
    directions = [d for d in (1, -1) if (probe_direction == d).any() and (direction == d).any()]
    for d in directions:
        probe, main = probe_direction == d, direction == d
        change += (harmonic_coefficients(probe_angle_rad[probe], probe_effort[probe], top)
                   - harmonic_coefficients(angle_rad[main], effort[main], top)) / len(directions)
    excluded = np.zeros(top + 1, dtype=bool)
    excluded[0] = True
    excluded[[k for k in (*orders, *exclude) if k <= top]] = True
    noise_power, _ = running_noise(np.abs(change) ** 2, excluded)
    at = np.asarray(orders)
    power = np.abs(change[at]) ** 2
    weight = np.where(power > 0, np.maximum(0.0, 1.0 - SHRINK * noise_power[at] / np.maximum(power, 1e-300)), 0.0)
    factor = speed_rad_s / (probe_speed_rad_s - speed_rad_s)
    return SpeedRipple(tuple(int(k) for k in orders), change[at], np.sqrt(noise_power[at]), weight,
                       weight * change[at] * factor, float(speed_rad_s), float(probe_speed_rad_s))
