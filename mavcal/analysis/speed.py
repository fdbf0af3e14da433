"""Ripple that grows with speed, told from cogging by a second sweep speed.

A sweep measures the effort at one speed, and some of it is no cogging at all: the driver's
dead time (and the back-EMF harmonics) leave a current ripple at 6 and 12 times the electrical
frequency that the current loop cannot reject, growing with speed (about in proportion, below
the loop's bandwidth) and the same in both directions, so the direction average keeps it.
On joint24n22p at 0.5 rad/s it is order 66 = 6 x 11 pole pairs, 1.5 % of the cogging RMS:
most of the model's error. A table played back at standstill or at another speed must not
hold it.

The speed probe (:mod:`mavcal.collect.sweep`) runs one more revolution at a higher speed in
each direction the sweep ran. At
the orders 6 x and 12 x the pole pairs, the change of each coefficient between the two speeds,
over the same directions, is that ripple's growth; the model keeps the coefficient extrapolated
to standstill, ``c(0) = c(v) - change * v / (v_probe - v)``, with the change shrunk toward zero
by its noise (positive-part James-Stein, ``max(0, 1 - 2 noise / |change|^2)``) so that a change
the noise could make is left alone. The noise is the change's spectrum at the nearby orders and
the inertial correction's error at the two speeds (the sweep's inertial effort grows with the
square of the speed, its factor is known to a tolerance: :func:`.inertia.inertia_scale`).

Where the dead-time order is a multiple of LCM(slots, poles) (drone1306, 9N12P: 36) the cogging
there is large, and a probe in one direction holds, beside the ripple sought, the current loop's
lag and the inertial effort's part out of phase with the cogging, both in proportion to it
(drone1306's forward probe: a change of 1.1-2.6e-4 A at orders 36 and 72 with no dead time in the
simulator, against 0.9-1.2e-4 A of noise): those orders are tested only by a probe that ran both
ways, whose direction average cancels them as the sweep's does (:func:`testable_orders`). Even
then the sweep correction's own error at the cogging's large orders grows with speed beyond its
inertia's tolerance, so the LCM multiples are tested only where the multiples the probe does not
test show no change beyond their noise (:func:`correction_consistent`): drone1306 at 0.5 and
1 rad/s, yes, and its order-36 error falls from 1.4-1.9e-4 to 0.3-1.5e-4 A (units 0-5, RMS
1.7e-4 -> 0.8e-4); at its calibration speed (1.3, probe 2.6 rad/s), no. The 12N14P profiles at
0.5 and 1 rad/s (order 84 = 12 x 7 pole pairs, no dead time there in the simulator): gbm2804 no
on 5 of 6 units; arm5208 and cm12n14p yes, all left alone but arm5208 unit 4 (weight 0.25, its
order-84 error 9.4e-5 -> 4.5e-5 A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .broadband import running_noise
from .inertia import chi2_survival
from .spectrum import harmonic_coefficients

SHRINK = 2.0  # the change is kept in proportion max(0, 1 - SHRINK * noise power / its power)
CORRECTION_CONSISTENCY = 0.01  # p-value below which the untested LCM multiples' change is the correction's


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
    # LCM multiples among the orders sought that were not tested: the correction erred at the untested
    # multiples (:func:`correction_consistent`)
    untested: tuple[int, ...] = ()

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
            "untested_orders": [int(k) for k in self.untested],
            "orders": [
                {"order": int(k), "change": float(abs(c)), "noise_rms": float(n), "weight": float(w),
                 "removed": float(abs(r)), "removed_phase_rad": float(np.angle(r))}
                for k, c, n, w, r in zip(self.orders, self.change, self.noise_rms, self.weight, self.correction)
            ],
        }


def shared_directions(direction: np.ndarray, probe_direction: np.ndarray) -> list[int]:
    """The travel directions (+1, -1) both the sweep and its probe ran: the change is their average."""
    return [d for d in (1, -1) if (probe_direction == d).any() and (direction == d).any()]


def testable_orders(orders: tuple[int, ...], directions: list[int], fundamental: int | None) -> tuple[int, ...]:
    """Of ``orders``, those a probe over ``directions`` (:func:`shared_directions`) can test: all
    where it ran both ways, else those that are no multiple of the cogging's ``fundamental``
    (LCM(slots, poles); see the module's note)."""
    if len(directions) == 2 or not fundamental:
        return tuple(orders) if directions else ()
    return tuple(k for k in orders if k % fundamental)


def correction_consistent(change: np.ndarray, noise_power: np.ndarray, orders: tuple[int, ...],
                          fundamental: int | None) -> bool:
    """Whether the multiples of ``fundamental`` (LCM(slots, poles)) up to the change's top that
    are not in ``orders`` (none of them tested: no ripple that grows with speed is sought there)
    show no change beyond ``noise_power`` (noise and the correction's stated error): chi-square,
    p >= CORRECTION_CONSISTENCY. Where they do, the sweep correction errs at the cogging's large
    orders by more than its tolerance says, and the change at a tested multiple is no measurement
    of the ripple (drone1306 at 1.3 and 2.6 rad/s, its calibration's speeds: order 108's change
    0.75-1.5e-3 A against 2.4e-4 of noise and stated error; taken as ripple, order 72's lifted the
    model error 0.43 -> 0.92 %). True where there is no such order to look at."""
    if not fundamental:
        return True
    control = [k for k in range(fundamental, change.size, fundamental) if k not in orders]
    if not control:
        return True
    chi2 = 2.0 * float(sum(abs(change[k]) ** 2 / noise_power[k] for k in control))
    return chi2_survival(chi2, 2 * len(control)) >= CORRECTION_CONSISTENCY


def probe_change(angle_rad: np.ndarray, direction: np.ndarray, values: np.ndarray, probe_angle_rad: np.ndarray,
                 probe_direction: np.ndarray, probe_values: np.ndarray, top: int) -> np.ndarray:
    """The probe's complex coefficients of ``probe_values`` minus the sweep's of ``values``, orders
    0..``top``, averaged over the directions both ran (:func:`shared_directions`)."""
    change = np.zeros(top + 1, dtype=complex)
    directions = shared_directions(direction, probe_direction)
    for d in directions:
        probe, main = probe_direction == d, direction == d
        change += (harmonic_coefficients(probe_angle_rad[probe], probe_values[probe], top)
                   - harmonic_coefficients(angle_rad[main], values[main], top)) / len(directions)
    return change


def speed_ripple(angle_rad: np.ndarray, direction: np.ndarray, effort: np.ndarray,
                 probe_angle_rad: np.ndarray, probe_direction: np.ndarray, probe_effort: np.ndarray,
                 orders: tuple[int, ...], exclude, speed_rad_s: float, probe_speed_rad_s: float,
                 correction_stderr: np.ndarray | None = None,
                 probe_correction_stderr: np.ndarray | None = None, fundamental: int | None = None,
                 sampling_change: np.ndarray | None = None) -> SpeedRipple:
    """Compare the main sweep (``angle_rad``, ``direction``, ``effort``: sweep-corrected points)
    with the probe at ``orders``, over the directions both ran. The noise of the change comes
    from its spectrum at the nearby orders outside ``orders`` and ``exclude`` (the model's
    selected orders, where the dynamics' correction may differ between the speeds), and from the
    sweep correction's 1-sigma error per point (``correction_stderr``, ``probe_correction_stderr``
    [effort unit]: :attr:`.points.Points.correction_stderr`, one error shared by every point of
    both), whose difference at each order is the change's error from it. With ``fundamental``
    (LCM(slots, poles)), its multiples among ``orders`` are left untested (``untested``) where those
    not among them show the correction erring (:func:`correction_consistent`). ``sampling_change``:
    the change (orders 0..2 x max(``orders``)) the sampling alone makes, taken off (a boxcar stream's:
    the model replayed through both speeds' motion and boxcar, :func:`.replay.boxcar_replay`)."""
    top = 2 * max(orders)
    change = probe_change(angle_rad, direction, effort, probe_angle_rad, probe_direction, probe_effort, top)
    if sampling_change is not None:
        change = change - sampling_change
    shared = np.zeros(top + 1, dtype=complex)  # the correction's 1-sigma error in the change
    if correction_stderr is not None and probe_correction_stderr is not None:
        shared = probe_change(angle_rad, direction, correction_stderr, probe_angle_rad, probe_direction,
                              probe_correction_stderr, top)
    excluded = np.zeros(top + 1, dtype=bool)
    excluded[0] = True
    excluded[[k for k in (*orders, *exclude) if k <= top]] = True
    noise_power, _ = running_noise(np.abs(change) ** 2, excluded)
    noise_power = noise_power + np.abs(shared) ** 2
    untested = ()
    if not correction_consistent(change, noise_power, orders, fundamental):
        untested = tuple(k for k in orders if not k % fundamental)
        orders = tuple(k for k in orders if k % fundamental)
    at = np.asarray(orders, dtype=np.int64)
    power = np.abs(change[at]) ** 2
    weight = np.where(power > 0, np.maximum(0.0, 1.0 - SHRINK * noise_power[at] / np.maximum(power, 1e-300)), 0.0)
    factor = speed_rad_s / (probe_speed_rad_s - speed_rad_s)
    return SpeedRipple(tuple(int(k) for k in orders), change[at], np.sqrt(noise_power[at]), weight,
                       weight * change[at] * factor, float(speed_rad_s), float(probe_speed_rad_s), untested)
