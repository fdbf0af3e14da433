"""Torque ripple decomposed into its causes, and its model against PWM frequency.

Piccoli's ripple model (dissertation ch. 5.2.5): the ripple of a motor + driver is the sum of
causes that depend differently on the PWM frequency f_pwm: cogging and friction (independent
of it), dead time (a voltage error V_bus * t_dead * f_pwm: grows with f_pwm), the PWM current
ripple (about V_bus / (L * f_pwm): falls with it) and a residual. Causes are told apart by
their signature in the measurements:

- slow sweeps both ways, the effort against mechanical angle: cogging is the part periodic in
  mechanical angle at the orders cogging physics predicts, friction the part that follows the
  travel direction;
- fast sweeps, the measured current minus what the controller commanded (after the current
  loop's own lag): dead time is the part periodic in electrical angle at 6x (12x...), the PWM
  current ripple the broadband rest above the current sensor's own noise (measured with the
  bridge off).

Pure functions on arrays; efforts and currents in A (the caller converts to Nm with Kt),
angles in mechanical rad, frequencies in Hz. Uncertainties are 1-sigma standard errors.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal, special

from ..harmonics import HarmonicFit, fit_harmonics
from .spectrum import boxcar_gain, harmonic_coefficients

COMPONENTS = ("cogging", "friction", "dead_time", "current_ripple", "residual")


@dataclass(frozen=True)
class Estimate:
    """A value and its 1-sigma standard error, in the unit its name says."""

    value: float
    stderr: float

    def scaled(self, factor: float) -> Estimate:
        return Estimate(self.value * factor, self.stderr * abs(factor))

    def as_dict(self) -> dict:
        return {"value": self.value, "stderr": self.stderr}


def _rms_of_harmonics(fit: HarmonicFit, orders) -> Estimate:
    """RMS [fit's unit] of the fitted harmonics at ``orders`` (sqrt(sum a^2 / 2)), with its error."""
    keep = np.isin(fit.orders, list(orders))
    a, se = fit.amplitudes[keep], fit.amplitude_stderr[keep]
    rms = float(np.sqrt(np.sum(a**2) / 2))
    stderr = float(np.sqrt(np.sum((a * se) ** 2)) / (2 * rms)) if rms > 0 else float(np.sqrt(np.sum(se**2) / 2))
    return Estimate(rms, stderr)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - np.mean(x)) ** 2)))


# --- slow sweeps: cogging and friction -------------------------------------------------------
@dataclass(frozen=True)
class MechanicalRipple:
    """What the slow sweeps show, in A. ``total_rms`` is the effort's RMS about its mean, less a
    known load's order 1 (a load is not ripple)."""

    cogging_rms: Estimate
    friction: Estimate  # half the forward - backward effort: its RMS contribution
    total_rms: float
    fit: HarmonicFit  # the predicted orders, order 1 and the sidebands of 1x and 2x the fundamental, with the direction


def mechanical_ripple(angle_rad: np.ndarray, effort_a: np.ndarray, direction: np.ndarray, predicted,
                      fundamental: int, max_order: int, load_order: bool = True) -> MechanicalRipple:
    """Friction: the coefficient of the travel direction, fitted jointly with the ``predicted``
    cogging orders, order 1 and the sidebands of 1x and 2x the ``fundamental`` (``fit``:
    eccentricity, Kt).
    Cogging: every harmonic of orders 2..``max_order`` of the effort with friction removed
    (measured motors have many orders besides the predicted ones); order 1 is a gravity load's
    when ``load_order``, else cogging too. The noise's share of the summed power is removed."""
    direction = np.sign(direction).astype(float)
    sidebands = {k + d for k in (fundamental, 2 * fundamental) for d in (-1, 1) if k + d <= max_order}
    orders = sorted(set(predicted) | {1} | sidebands)
    fit = fit_harmonics(angle_rad, effort_a, orders, regressors={"direction": direction})
    friction = Estimate(abs(fit.regressors["direction"]), fit.regressor_stderr["direction"])
    periodic = effort_a - fit.regressors["direction"] * direction
    coef = harmonic_coefficients(angle_rad, periodic, max_order)
    first = 2 if load_order else 1
    power = np.abs(coef[first:]) ** 2 / 2
    # noise adds 2 sigma^2 / N to each order's power a^2 / 2 (cos and sin: variance 2 sigma^2 / N each)
    noise = 2 * fit.residual_rms**2 / angle_rad.size
    rms = math.sqrt(max(0.0, float(np.sum(power - noise))))
    stderr = math.sqrt(float(np.sum(2 * power * noise))) / (2 * rms) if rms > 0 else math.sqrt(noise * power.size)
    load_power = abs(coef[1]) ** 2 / 2 if load_order else 0.0
    total = math.sqrt(max(0.0, _rms(effort_a) ** 2 - load_power))
    return MechanicalRipple(Estimate(rms, stderr), friction, total, fit)


def eccentricity_from_sidebands(fit: HarmonicFit, order: int) -> Estimate:
    """Encoder eccentricity [rad] (order-1 angle error e*sin(theta + phi)) from the sidebands
    it puts beside cogging order ``order``: a*cos(k*(theta - e*sin(theta))) has sidebands at
    k-1 and k+1 of a*J1(k*e) each beside a*J0(k*e), so (a_(k-1) + a_(k+1)) / a_k = 2 J1(x) / J0(x)
    with x = k*e (about k*e for small x), solved for x."""
    index = {int(k): i for i, k in enumerate(fit.orders)}
    if not all(k in index for k in (order - 1, order, order + 1)):
        raise ValueError(f"the fit needs orders {order - 1}, {order} and {order + 1}")
    a = fit.amplitudes[[index[order - 1], index[order], index[order + 1]]]
    se = fit.amplitude_stderr[[index[order - 1], index[order], index[order + 1]]]
    ratio = (a[0] + a[2]) / a[1]

    def excess(x):
        return 2 * special.j1(x) / special.j0(x) - ratio

    x = optimize.brentq(excess, 0.0, 2.0) if 0 < ratio < 2 * special.j1(2.0) / special.j0(2.0) else ratio
    slope = 2 * (special.j0(x) ** 2 + special.j1(x) ** 2 - special.j1(x) * special.j0(x) / max(x, 1e-12)) \
        / special.j0(x) ** 2 if x > 0 else 1.0  # d(2 J1/J0)/dx
    ratio_se = ratio * math.hypot(math.hypot(se[0], se[2]) / max(a[0] + a[2], 1e-300), se[1] / a[1])
    return Estimate(float(x / order), float(ratio_se / slope / order))


def kt_from_load(fit: HarmonicFit, load_nm: float) -> Estimate:
    """Torque constant [Nm/A] from a known gravity load of amplitude ``load_nm`` (m*g*l):
    the order-1 harmonic of the holding effort [A] is load / Kt."""
    index = {int(k): i for i, k in enumerate(fit.orders)}
    if 1 not in index:
        raise ValueError("the fit needs order 1")
    a, se = fit.amplitudes[index[1]], fit.amplitude_stderr[index[1]]
    return Estimate(float(load_nm / a), float(load_nm * se / a**2))


# --- fast sweeps: dead time and PWM current ripple --------------------------------------------
def uncommanded_current(current_a: np.ndarray, command_a: np.ndarray, sample_rate_hz: float,
                        current_bandwidth_hz: float) -> np.ndarray:
    """Measured current minus the command passed through the current loop's first-order lag
    (one contiguous run of samples): the current the controller did not ask for. Exact at the
    loop rate; with decimated samples the lag is applied at their rate (an approximation)."""
    alpha = 1.0 - math.exp(-2.0 * math.pi * current_bandwidth_hz / sample_rate_hz)
    tracked = signal.lfilter([alpha], [1.0, alpha - 1.0], command_a, zi=[(1.0 - alpha) * command_a[0]])[0]
    return current_a - tracked


@dataclass(frozen=True)
class DriverRipple:
    """What the fast sweeps show, in A. ``total_rms`` is the uncommanded current's RMS."""

    dead_time_rms: Estimate  # the electrical-angle harmonics
    current_ripple_rms: Estimate  # broadband, above the sensor's noise floor
    sensor_noise_rms: float
    total_rms: float
    fit: HarmonicFit


def driver_ripple(angle_rad: np.ndarray, uncommanded_a: np.ndarray, pole_pairs: int, sensor_noise_rms_a: float,
                  sensor_noise_samples: int, electrical_orders=(6, 12), boxcar_cycles: int = 1,
                  speed_rad_s: float = 0.0, loop_rate_hz: float = 1.0) -> DriverRipple:
    """Dead time: harmonics of the uncommanded current at ``electrical_orders`` x the
    electrical frequency (mechanical orders ``k * pole_pairs``). Current ripple: what is left,
    less the sensor noise (measured the same way, ``sensor_noise_samples`` samples with the
    bridge off) in quadrature. Samples that are means of ``boxcar_cycles`` control cycles (a
    link-limited stream at ``speed_rad_s``) are corrected for the average: each harmonic by the
    boxcar's gain at its frequency, the broadband power (white at the loop rate) by the count."""
    orders = [k * pole_pairs for k in electrical_orders]
    fit = fit_harmonics(angle_rad, uncommanded_a, orders)
    gain = boxcar_gain(np.array(orders) * speed_rad_s / (2 * math.pi), boxcar_cycles, loop_rate_hz)
    corrected = dataclasses.replace(fit, amplitudes=fit.amplitudes / gain, amplitude_stderr=fit.amplitude_stderr / gain)
    dead_time = _rms_of_harmonics(corrected, orders)
    rest2, floor2 = fit.residual_rms**2, sensor_noise_rms_a**2
    ripple = math.sqrt(max(0.0, rest2 - floor2) * boxcar_cycles)
    # variance of a sample variance: 2 sigma^4 / N; d(sqrt v) = dv / (2 sqrt v)
    var_se = boxcar_cycles * math.hypot(rest2 * math.sqrt(2.0 / uncommanded_a.size),
                                        floor2 * math.sqrt(2.0 / max(1, sensor_noise_samples)))
    ripple_se = var_se / (2 * ripple) if ripple > 0 else math.sqrt(var_se)
    total = math.sqrt(dead_time.value**2 + ripple**2 + floor2 * boxcar_cycles)
    return DriverRipple(dead_time, Estimate(ripple, ripple_se), sensor_noise_rms_a * math.sqrt(boxcar_cycles),
                        total if boxcar_cycles > 1 else _rms(uncommanded_a), fit)


@dataclass(frozen=True)
class Decomposition:
    """The ripple at one PWM frequency, every component an RMS in one unit (A, or Nm scaled)."""

    pwm_hz: float
    ripple_rms: float  # measured total
    components: dict[str, Estimate]

    def scaled(self, factor: float) -> Decomposition:
        return Decomposition(self.pwm_hz, self.ripple_rms * factor,
                             {name: c.scaled(factor) for name, c in self.components.items()})


def decompose(pwm_hz: float, mech: MechanicalRipple, drv: DriverRipple) -> Decomposition:
    """Combine both measurements: the total is the slow-sweep effort RMS and the fast-sweep
    uncommanded current RMS in quadrature (independent causes add in power); the residual is
    what the named components leave of it (sensor and encoder noise, torque ripple x current)."""
    total = math.hypot(mech.total_rms, drv.total_rms)
    named = {"cogging": mech.cogging_rms, "friction": mech.friction,
             "dead_time": drv.dead_time_rms, "current_ripple": drv.current_ripple_rms}
    left = total**2 - sum(c.value**2 for c in named.values())
    named_se = math.sqrt(sum((c.value * c.stderr) ** 2 for c in named.values()))
    residual = math.sqrt(max(0.0, left))
    named["residual"] = Estimate(residual, named_se / residual if residual > 0 else math.sqrt(named_se))
    return Decomposition(float(pwm_hz), total, named)


# --- the model against PWM frequency ----------------------------------------------------------
@dataclass(frozen=True)
class RippleModel:
    """total(f)^2 = constant^2 + (dead_time_per_hz * f)^2 + (current_ripple_hz / f)^2, in the
    unit of the decompositions it was fitted to; ``r2`` of the model total against the measured."""

    constant_rms: Estimate  # cogging, friction, residual: independent of f_pwm
    dead_time_per_hz: Estimate  # dead-time RMS per Hz of PWM frequency
    current_ripple_hz: Estimate  # current-ripple RMS times the PWM frequency
    r2: float

    def total(self, pwm_hz) -> np.ndarray:
        f = np.asarray(pwm_hz, dtype=float)
        return np.sqrt(self.constant_rms.value**2 + (self.dead_time_per_hz.value * f) ** 2
                       + (self.current_ripple_hz.value / f) ** 2)

    def optimum_hz(self) -> float:
        """Where the model total is least: dead time and current ripple equal, f = sqrt(b / a)."""
        return math.sqrt(self.current_ripple_hz.value / self.dead_time_per_hz.value)

    def recommend(self, low_hz: float, high_hz: float, switching_weight: float = 0.0) -> float:
        """The PWM frequency in [low_hz, high_hz] minimizing total(f) * (1 + switching_weight *
        f / 100 kHz): switching losses grow with f, ``switching_weight`` says how much they count."""
        grid = np.geomspace(low_hz, high_hz, 2001)
        cost = self.total(grid) * (1.0 + switching_weight * grid / 100e3)
        if switching_weight == 0.0 and low_hz <= self.optimum_hz() <= high_hz:
            return self.optimum_hz()
        return float(grid[int(np.argmin(cost))])


def current_loop_leak(pole_pairs: int, speed_rad_s: float, current_bandwidth_hz: float) -> float:
    """Share of a 6x-electrical voltage error a first-order current loop leaves as current
    (relative to error / R): its sensitivity at 6 p v, min(1, 6 p v / w_bw)."""
    return min(1.0, 6 * pole_pairs * speed_rad_s / (2 * math.pi * current_bandwidth_hz))


def effective_deadtime_s(model: RippleModel, bus_voltage_v: float, resistance_ohm: float, leak: float) -> Estimate:
    """Dead time [s] behind the fitted slope (model in A): the 6x residual's amplitude is
    (V_bus t f / R) * leak, its RMS that / sqrt(2)."""
    return model.dead_time_per_hz.scaled(math.sqrt(2) * resistance_ohm / (bus_voltage_v * leak))


def effective_inductance_h(model: RippleModel, bus_voltage_v: float) -> Estimate:
    """Phase inductance [H] behind the fitted coefficient (model in A): the sampled ripple is
    uniform within +-V_bus / (8 L f), RMS V_bus / (8 sqrt(3) L f)."""
    b = model.current_ripple_hz
    scale = bus_voltage_v / (8 * math.sqrt(3))
    return Estimate(scale / b.value, scale * b.stderr / b.value**2)


def _slope_through_origin(x: np.ndarray, y: np.ndarray, se: np.ndarray) -> Estimate:
    """y = c * x by weighted least squares; the error from the scatter or the points' own
    errors, whichever is larger."""
    w = 1.0 / np.maximum(se, 1e-12 * max(float(np.max(np.abs(y))), 1e-300)) ** 2
    sxx = float(np.sum(w * x * x))
    c = float(np.sum(w * x * y) / sxx)
    stat = math.sqrt(1.0 / sxx)
    if x.size > 1:
        chi2 = float(np.sum(w * (y - c * x) ** 2)) / (x.size - 1)
        stat *= math.sqrt(max(1.0, chi2))
    return Estimate(c, stat)


def fit_ripple_model(decompositions: list[Decomposition]) -> RippleModel:
    """Fit the physical laws to the components (dead time ~ f, current ripple ~ 1/f) and the
    constant to what the measured totals leave beside the measured dead time and current ripple,
    then score the model total against the measured totals."""
    if len(decompositions) < 2:
        raise ValueError("the ripple model needs at least two PWM frequencies")
    f = np.array([d.pwm_hz for d in decompositions])
    comp = {name: np.array([d.components[name].value for d in decompositions]) for name in COMPONENTS}
    err = {name: np.array([d.components[name].stderr for d in decompositions]) for name in COMPONENTS}
    a = _slope_through_origin(f, comp["dead_time"], err["dead_time"])
    b = _slope_through_origin(1.0 / f, comp["current_ripple"], err["current_ripple"])
    measured = np.array([d.ripple_rms for d in decompositions])
    rest2 = measured**2 - comp["dead_time"] ** 2 - comp["current_ripple"] ** 2
    c2 = float(np.mean(rest2))
    c2_se = float(np.std(rest2, ddof=1) / math.sqrt(f.size)) if f.size > 1 else abs(c2)
    c = math.sqrt(max(c2, 0.0))
    constant = Estimate(c, c2_se / (2 * c) if c > 0 else math.sqrt(c2_se))
    model = RippleModel(constant, a, b, r2=float("nan"))
    residual = measured - model.total(f)
    spread = float(np.sum((measured - measured.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residual**2)) / spread if spread > 0 else float("nan")
    return RippleModel(constant, a, b, r2)


# --- friction against speed -------------------------------------------------------------------
@dataclass(frozen=True)
class FrictionVsSpeed:
    """friction(v) = coulomb + (stiction - coulomb) * exp(-(v / stribeck)^2) + viscous * v,
    in A (and A/(rad/s)); the Stribeck terms are None where the speeds do not resolve them."""

    coulomb: Estimate
    viscous_per_rad_s: Estimate
    stribeck_excess: Estimate | None  # stiction - coulomb
    stribeck_velocity_rad_s: Estimate | None


def friction_vs_speed(speed_rad_s: np.ndarray, friction_a: np.ndarray, stderr_a: np.ndarray) -> FrictionVsSpeed:
    """Coulomb + viscous by weighted linear least squares; the Stribeck terms by a nonlinear
    fit, kept only when the excess at low speed is at least 3 sigma and its velocity is finite."""
    v, y, se = (np.asarray(x, dtype=float) for x in (speed_rad_s, friction_a, stderr_a))
    if v.size < 2:
        raise ValueError("friction against speed needs at least two speeds")
    sigma = np.maximum(se, 1e-9 * max(float(np.max(np.abs(y))), 1e-300))
    design = np.stack([np.ones_like(v), v], axis=1) / sigma[:, None]
    coef, *_ = np.linalg.lstsq(design, y / sigma, rcond=None)
    cov = np.linalg.inv(design.T @ design)
    if v.size > 2:
        chi2 = float(np.sum(((y - coef[0] - coef[1] * v) / sigma) ** 2)) / (v.size - 2)
        cov *= max(1.0, chi2)
    linear = FrictionVsSpeed(Estimate(float(coef[0]), float(math.sqrt(cov[0, 0]))),
                             Estimate(float(coef[1]), float(math.sqrt(cov[1, 1]))), None, None)
    if v.size < 4:
        return linear

    def law(x, fc, fs, vs, b):
        return fc + fs * np.exp(-((x / vs) ** 2)) + b * x

    with warnings.catch_warnings():
        warnings.simplefilter("error", optimize.OptimizeWarning)  # no covariance: not resolved
        try:
            p, pcov = optimize.curve_fit(law, v, y, p0=[coef[0], max(y[0] - coef[0], 1e-9), float(np.min(v)) * 2,
                                                        coef[1]], sigma=sigma, absolute_sigma=False, maxfev=4000)
        except (RuntimeError, ValueError, optimize.OptimizeWarning):
            return linear
    perr = np.sqrt(np.diag(pcov))
    if not np.all(np.isfinite(perr)) or p[1] < 3 * perr[1] or p[2] <= 0:
        return linear
    return FrictionVsSpeed(Estimate(float(p[0]), float(perr[0])), Estimate(float(p[3]), float(perr[3])),
                           Estimate(float(p[1]), float(perr[1])), Estimate(float(p[2]), float(perr[2])))
