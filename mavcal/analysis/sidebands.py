"""The cogging current's sidebands: the drive's torque-per-amp ripple, the encoder's eccentricity.

A sine-commutated drive's torque per amp ripples with the electrical angle (back-EMF harmonics,
current-sensing gain and offset errors): ``Kt (1 + r cos(m p angle + phi))`` at m = 6 and 12
times the pole pairs p. The current that holds the cogging torque ``tau(angle)`` is
``tau / Kt(angle)``, the cogging current times ``1 - r cos(...)`` to first order: every cogging
order k carries sidebands at ``k + m p`` and ``|k - m p|``, and their ratio to order k is one
complex number per multiple m, the same for every k.

Selection tests each sideband on its own evidence, and most sit near the noise (joint24n22p
sweeps: order 330 = 264 + 66 is 0.2-0.3 % of the cogging RMS and was kept in one unit of six).
One ratio per multiple, fitted by weighted least squares to the residual at every sideband order
selection left out, pools that evidence. A ratio is kept where its two parts stand out of their
noise at selection's false-alarm rate, then in proportion to its evidence (positive-part
shrinkage, as the speed probe's corrections are), so a drive without such ripple adds nothing.
The noise is the residual spectrum's floor, which on a dense map also holds the many small
orders: for one ratio they are noise too. Orders the speed probe tests (``m p`` itself, the
dead-time ripple's) are not sidebands.

An eccentric encoder reads ``angle + e sin(angle + phi)`` (an order-1 angle error), so a map
indexed by its reading holds every cogging order k phase-modulated: ``-(k e / 2) exp(i phi)`` times
order k at k + 1 and ``(k e / 2) exp(-i phi)`` at k - 1 to first order, one complex number for
every k again, now weighted by k. It is the stage's third ratio (shift 1, ``angle_error``), fitted to
what the torque-ripple ratios leave (fitted with them, its columns shared orders with theirs and
took the evidence of gbm2804's 6 x electrical ripple below its threshold, 1.06x the model error):
selection keeps a sideband beside a strong carrier on its own evidence (drone1306's 35 and 37
beside 36), but those of weaker carriers sit near the noise (its 107 and 109 beside 108, 3.6 and
2.7 sigma at 127 samples/s: 1.3 % of the cogging RMS left out, most of the model's error). The
ratio is fitted, like the others, to the orders selection left out, with every selected order as
a carrier, the sidebands it kept among them; their own sidebands are the angle error's second
order, which first order overstates, so where selection kept the strongest sidebands the ratio
reads low as an eccentricity (gbm2804 unit 1: 0.86 of its 3.47 mrad). It is the first-order angle
error that best models what was left out, not a measurement of the encoder (``characterize``
measures that). Fitting it to the kept sidebands as well, on the predicted carriers alone, read
the eccentricity within 6 % on five simulated units but modelled less (arm5208 at 88 samples/s:
0.46 % error against 0.24 %).

The ripple acts on the friction current too: a one-direction map's effort holds friction as well,
``tau_f / Kt(angle)``, so its mean effort ``I0`` puts ``2 I0 q`` at each shift itself
(:meth:`Sidebands.on_friction`). Two directions cancel it in their average; one direction leaves
it in the map, where it is not cogging.

Pure functions on arrays; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .interval import ErrorPart
from .selection import FALSE_ALARM
from .spectrum import series
from .speed import SHRINK

ECCENTRICITY = 1  # the shift of the encoder's eccentricity: an order-1 angle error
KEEP_CHI2 = -2.0 * math.log(FALSE_ALARM)  # chi-square of 2 that noise alone exceeds with probability FALSE_ALARM


@dataclass(frozen=True)
class Sidebands:
    """The sideband content the torque-per-amp ripple puts on the selected orders. Efforts are
    in the data's effort unit; complex values are ``amplitude * exp(i phase)`` of
    ``amplitude cos(order angle + phase)``."""

    shifts: tuple[int, ...]  # m x pole pairs, one per ripple multiple; 1 for the encoder's eccentricity
    angle_error: tuple[bool, ...]  # per shift: an angle error's phase modulation (sidebands k times the ratio)
    ratio: np.ndarray  # complex per shift, as kept: upper sideband / carrier (-r/2 exp(i phi); / k for an angle error)
    ratio_noise_rms: np.ndarray  # RMS of the noise in each fitted ratio (complex amplitude)
    ratio_error_rms: np.ndarray  # RMS error of each ratio as kept: its noise and what shrinking leaves (0: not kept)
    weight: np.ndarray  # shrinkage of each ratio, 0..1
    orders: np.ndarray  # int, the sideband orders modelled (those of the ratios kept)
    coefficients: np.ndarray  # complex, at ``orders``
    coefficient_stderr: np.ndarray  # of each coefficient's amplitude [effort unit]
    error_part: ErrorPart  # of the model's mean-square error: the ratios' noise and what shrinking leaves

    @property
    def kt_ripple_fraction(self) -> np.ndarray:
        """r per shift: the torque-per-amp ripple's amplitude as a fraction of Kt (as kept); for
        the angle error's shift its amplitude e [rad]."""
        return 2.0 * np.abs(self.ratio)

    def evaluate(self, angle_rad: np.ndarray) -> np.ndarray:
        """The sideband content at ``angle_rad`` [effort unit]."""
        return series(self.orders, self.coefficients, angle_rad)

    def on_friction(self, friction: float, held) -> FrictionRipple:
        """The content the kept ratios put on a constant ``friction`` current [effort unit]:
        ``2 friction q`` at each shift (the ripple's product with order 0) among the orders
        ``held`` (those the model holds: elsewhere there is nothing to take it out of)."""
        kt = ~np.asarray(self.angle_error, dtype=bool)  # an angle error does not act on a constant current
        kept = (self.weight > 0) & kt & np.isin(np.asarray(self.shifts), list(held))
        return FrictionRipple(tuple(int(s) for s in np.asarray(self.shifts)[kept]), 2.0 * friction * self.ratio[kept],
                              2.0 * abs(friction) * self.ratio_error_rms[kept] / math.sqrt(2.0), friction)

    def joined(self, other: Sidebands) -> Sidebands:
        """This stage's ratios and ``other``'s as one: their orders' content summed order by order,
        standard errors in quadrature, error parts added."""
        content: dict[int, tuple[complex, float]] = {}
        for part in (self, other):
            for k, c, se in zip(part.orders, part.coefficients, part.coefficient_stderr):
                total, variance = content.get(int(k), (0j, 0.0))
                content[int(k)] = (total + c, variance + float(se) ** 2)
        orders = np.array(sorted(content), dtype=np.int64)
        return Sidebands(self.shifts + other.shifts, self.angle_error + other.angle_error,
                         np.concatenate([self.ratio, other.ratio]),
                         np.concatenate([self.ratio_noise_rms, other.ratio_noise_rms]),
                         np.concatenate([self.ratio_error_rms, other.ratio_error_rms]),
                         np.concatenate([self.weight, other.weight]), orders,
                         np.array([content[int(k)][0] for k in orders], dtype=complex),
                         np.sqrt([content[int(k)][1] for k in orders]),
                         ErrorPart(self.error_part.mean_square + other.error_part.mean_square,
                                   self.error_part.variance + other.error_part.variance))

    def as_dict(self) -> dict:
        def shift(s, angle_error, r, n, w) -> dict:
            size = ({"cause": "encoder eccentricity", "angle_error_rad": float(2 * abs(r)),
                     "angle_error_stderr_rad": float(2 * n)} if angle_error else
                    {"cause": "torque-per-amp ripple", "kt_ripple_fraction": float(2 * abs(r)),
                     "kt_ripple_stderr": float(2 * n)})
            return {"order_shift": int(s), **size, "phase_rad": float(np.angle(-r)) if r else 0.0, "weight": float(w)}

        return {
            "shifts": [shift(*row) for row in zip(self.shifts, self.angle_error, self.ratio, self.ratio_noise_rms,
                                                  self.weight)],
            "orders": int(self.orders.size),
            "rms": float(np.sqrt(np.sum(np.abs(self.coefficients) ** 2) / 2.0)),
            "predicted_error_rms": float(np.sqrt(self.error_part.mean_square)),
        }


@dataclass(frozen=True)
class FrictionRipple:
    """The torque-per-amp ripple on a one-direction map's friction current, at the ripple's
    shifts: the part of the map there that is not cogging. Fields as the speed probe's
    (:class:`.speed.SpeedRipple`), so one step takes either out of the model (:func:`.fit.take_out`)."""

    orders: tuple[int, ...]  # the shifts whose ratio was kept
    correction: np.ndarray  # complex content at each order [effort unit]
    component_stderr: np.ndarray  # each one's error per component of the complex coefficient [effort unit]
    friction: float  # the friction current it rides on (the map's mean effort) [effort unit]

    def note(self, effort_unit: str) -> str:
        """The fit's note: the friction current, and what came out at which orders."""
        parts = ", ".join(f"{abs(c):.3g} {effort_unit} at order {k}" for k, c in zip(self.orders, self.correction))
        return (f"one direction: the map's friction current ({self.friction:.3g} {effort_unit}) times the drive's "
                f"torque-per-amp ripple is not cogging: {parts}, taken out of the model")


def _angle_error_flags(angle_error, count: int) -> tuple[bool, ...]:
    """``angle_error`` as one flag per shift, the shifts it does not name not an angle error's."""
    return tuple(bool(f) for f in angle_error) + (False,) * (count - len(angle_error))


def sideband_design(carriers: dict[int, complex], shifts: tuple[int, ...], top: int, exclude,
                    angle_error: tuple[bool, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """The sideband orders of ``carriers`` (order -> complex coefficient) at each of ``shifts``,
    up to ``top`` and outside ``exclude``, and the design mapping the real and imaginary parts
    of each shift's ratio to their coefficients: (orders, complex array [orders, 2 x shifts]).

    With ratio q at shift s, carrier c at order k gives ``q c`` at k + s, ``conj(q) c`` at
    k - s (k > s) and ``q conj(c)`` at s - k (k < s): the terms of ``Re(c e^{ik angle})``
    times ``2 Re(q e^{is angle})``. A shift flagged in ``angle_error`` (default none) is an
    error ``2 Im(q e^{is angle})`` [rad] in the angle instead (the map at an angle holds the
    carriers at that angle plus it): to first order it adds that times the carriers' slope,
    ``k q c`` at k + s and ``-k conj(q) c`` at k - s."""
    excluded = {int(k) for k in exclude}
    flags = _angle_error_flags(angle_error, len(shifts))
    columns: dict[int, np.ndarray] = {}
    for i, s in enumerate(shifts):
        for k, c in carriers.items():
            c, sign = (k * c, -1.0) if flags[i] else (c, 1.0)  # an angle error: the slope, the lower side negated
            lower = (k - s, sign * c, -sign * 1j * c) if k > s else (s - k, sign * np.conj(c), sign * 1j * np.conj(c))
            for j, real_part, imag_part in ((k + s, c, 1j * c), lower):
                if 1 <= j <= top and j != s and j not in excluded:
                    row = columns.setdefault(j, np.zeros(2 * len(shifts), dtype=complex))
                    row[2 * i] += real_part
                    row[2 * i + 1] += imag_part
    orders = np.array(sorted(columns), dtype=np.int64)
    design = np.array([columns[j] for j in orders]).reshape(len(orders), 2 * len(shifts))
    return orders, design


def fit_sidebands(residual: np.ndarray, floor: np.ndarray, carriers: dict[int, complex],
                  shifts: tuple[int, ...], exclude, angle_error: tuple[bool, ...] = ()) -> Sidebands:
    """Fit one ratio per shift to ``residual`` (complex coefficients by order, index 0 unused:
    the data minus the selected orders) at the carriers' sideband orders outside ``exclude``,
    each weighted by its noise: ``floor`` (Rayleigh scale per order, the noise of each part).
    ``angle_error``: the shifts that are an angle error's (:func:`sideband_design`)."""
    top = residual.size - 1
    flags = _angle_error_flags(angle_error, len(shifts))
    orders, design = sideband_design(carriers, shifts, top, exclude, flags)
    n = 2 * len(shifts)
    none = np.zeros(len(shifts))
    empty = Sidebands(tuple(shifts), flags, np.zeros(len(shifts), complex), none, none, none,
                      np.zeros(0, np.int64), np.zeros(0, complex), np.zeros(0), ErrorPart(0.0, 0.0))
    if orders.size < len(shifts) or not np.all(floor[orders] > 0):
        return empty
    scale = 1.0 / floor[orders]
    a = np.concatenate([design.real, design.imag]) * np.concatenate([scale, scale])[:, None]
    y = np.concatenate([residual[orders].real, residual[orders].imag]) * np.concatenate([scale, scale])
    normal = a.T @ a
    if np.linalg.matrix_rank(normal) < n:
        return empty
    cov = np.linalg.inv(normal)
    beta = cov @ (a.T @ y)
    weight, chi2 = np.zeros(len(shifts)), np.zeros(len(shifts))
    for i in range(len(shifts)):
        b, v = beta[2 * i : 2 * i + 2], cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2]
        chi2[i] = float(b @ np.linalg.solve(v, b))
        # kept where it stands out of the noise at FALSE_ALARM (as an order is), then in proportion
        # max(0, 1 - SHRINK * noise power / its power); noise power / power = 2 / chi2
        if chi2[i] > KEEP_CHI2:
            weight[i] = max(0.0, 1.0 - SHRINK * 2.0 / chi2[i])
    kept = np.repeat(weight, 2) * beta
    coefficients = design @ kept
    parts = np.concatenate([design.real, design.imag])
    # each kept ratio's noise on every order (E|noise|^2, the unshrunk fit's), and its error in the
    # noise's units: the noise and the shrinking's bias (1 - w)^2 of the power above the noise
    # (Stein's unbiased risk estimate for two parts, 2 + (1 - w)^2 (chi2 - 2), over 2). A ratio
    # left out adds nothing here: its content stays in the residual, where the broadband stage
    # keeps or counts it as before.
    power = np.zeros(orders.size)
    per_shift = np.zeros(len(shifts))  # of the model's mean-square error
    risk = np.where(weight > 0, 1.0 + (1.0 - weight) ** 2 * np.maximum(chi2 - 2.0, 0.0) / 2.0, 0.0)
    for i in np.flatnonzero(weight > 0):
        block = slice(2 * i, 2 * i + 2)
        var = np.einsum("ij,jk,ik->i", parts[:, block], cov[block, block], parts[:, block])
        var = var[: orders.size] + var[orders.size :]
        power += var
        per_shift[i] = float(var.sum()) / 2.0 * risk[i]
    ratio = kept[0::2] + 1j * kept[1::2]
    noise = np.sqrt(np.array([cov[2 * i, 2 * i] + cov[2 * i + 1, 2 * i + 1] for i in range(len(shifts))]))
    modelled = coefficients != 0  # the orders of the ratios kept
    # each shift's error is set by its two ratio parts: its square is about a chi-square of 2
    return Sidebands(tuple(int(s) for s in shifts), flags, ratio, noise, noise * np.sqrt(risk), weight,
                     orders[modelled], coefficients[modelled], np.sqrt(power[modelled] / 2.0),
                     ErrorPart(float(per_shift.sum()), float(np.sum(per_shift**2))))

