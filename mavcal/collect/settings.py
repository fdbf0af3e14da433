"""What a collection does: the hold and sweep parameters, their defaults and their checks.

Defaults come from the real-motor part of the profile: the cogging orders to resolve from
slots and poles (3 x LCM), settle thresholds from the encoder resolution, the sweep speed from
the velocity-loop bandwidth. Nothing here reads the simulator's ``[sim]`` physics, so ``mavcal collect --device sim://gbm2804 -o x.mcap`` needs no other flag. Every
parameter is written into the recording (``method`` metadata) and read back by ``--resume``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..device.base import Device
from ..device.errors import DeviceUnsupported
from ..device.values import Gains
from ..errors import InputError
from ..harmonics import speed_orders
from ..profiles import Profile
from ..waveform import MIN_PROBE_SPEED_RATIO

DIRECTIONS = {"both": (1, -1), "fwd": (1,), "bwd": (-1,)}

# Hold samples are recorded and averaged at this rate: the effort is already filtered by the
# velocity estimator, so 1 kHz loses little averaging and keeps hold recordings small.
HOLD_SAMPLE_RATE_HZ = 1000.0

# Sweep speed: fraction of the cogging lost to the inertia of the rotor (see default_sweep_speed).
SWEEP_INERTIAL_ERROR = 0.01
# Sweep speed when the velocity-loop bandwidth is unknown (no gains, Kt or inertia), and the
# range any default stays in: above the Stribeck region of small motors' bearings (steady
# sliding friction, which cancels between directions), below where inertia dominates.
FALLBACK_SWEEP_SPEED_RAD_S = 0.5
# Assumed spectrum of an ideal motor's cogging for the sweep speed: the m-th multiple of
# LCM(slots, poles) has m**-2 of the fundamental's amplitude (the shipped profiles' listed
# multiples fall at least that fast).
COGGING_MULTIPLE_FALLOFF = 2.0
SWEEP_SPEED_RANGE_RAD_S = (0.2, 2.0)
# Calibration sweeps correct the inertial share (J * measured angle'') in the fit, so they may
# run where the *uncorrected* share is this large on a 16384-count encoder; the correction's
# error scales with the count size (the angle's second derivative amplifies quantization), so
# the share allowed shrinks in proportion on coarser encoders. Measured on the shipped
# profiles (bench/calibration.py): at these speeds the fitted model stays within ~1.5 % of
# the simulator's truth on gbm2804, arm5208 and drone1306.
CORRECTED_INERTIAL_SHARE = 0.06
REFERENCE_CPR = 16384
# Noise part of the error budget: a pass's estimate is good enough when its standard error
# (from the in-pass residual) is below this fraction of the estimated cogging RMS. Half the
# 1.5 % model-error budget: in quadrature with a dynamics error of 1.3 % it stays within it.
# Measured (bench/results/2026-12-15/calibration-accuracy.md): one pass reads 0.1-0.4 % on
# arm5208, gbm2804 and drone1306, 0.71-0.73 % on joint24n22p (whose second pass would lower the
# model error by 0.1-0.15 points: its error is the driver's dead-time ripple, not noise).
NOISE_BUDGET = 0.0075
# ... and never slower than this [rad/s]: one pass each way then takes 26 s of device time,
# which with the verification keeps a calibration inside 40 s (the correction's error at
# this speed is the fit's floor on the stiffest profile, joint24n22p: 1.8-1.9 % at 0.25-0.5).
MIN_CALIBRATION_SPEED_RAD_S = 0.5
# Speed probe (collect.sweep, analysis.speed): collect's and calibrate's run at this multiple of
# the sweep speed (none may run below waveform.MIN_PROBE_SPEED_RATIO x: the standstill
# extrapolation divides the change by the speed difference).
PROBE_SPEED_RATIO = 2.0
# Share of each sweep run-up, next to the revolution, recorded as measured: the analysis's
# angle and acceleration filters need samples beyond both ends of the revolution, and drop
# them (the turnaround transient is in the first two thirds: six time constants of the run-up).
SWEEP_CONTEXT_SHARE = 1.0 / 3.0
# Run-up [s] of calibration and verification sweeps: six time constants of the slowest shipped
# position loop (pos_gain 40/s: 25 ms), so the turnaround transient is below 0.3 % when the
# measured window starts (the general default, 0.3 s, is generous for unknown tunings).
CALIBRATION_RUNUP_S = 0.15


@dataclass(frozen=True)
class SafetyLimits:
    """Host-side abort thresholds, checked on every sample (the device has its own, too)."""

    effort: float  # |feedback effort| in the device's effort unit
    position_error_rad: float  # |setpoint - measured angle|
    temperature_c: float  # winding temperature

    @classmethod
    def for_profile(cls, profile: Profile, effort: float | None = None, position_error_rad: float | None = None,
                    temperature_c: float | None = None) -> SafetyLimits:
        lim = profile.limits
        unit = profile.controller.effort_unit
        if effort is None and unit == "Nm" and profile.motor.kt_nm_per_a is None:
            raise InputError("--effort-limit: give it in Nm (the profile has no motor.kt to convert limits.current)")
        default_effort = {"A": lim.current_a, "Nm": lim.current_a * (profile.motor.kt_nm_per_a or 0.0),
                          "duty": 1.0}[unit]
        return cls(
            effort=default_effort if effort is None else effort,
            position_error_rad=lim.position_error_rad if position_error_rad is None else position_error_rad,
            temperature_c=lim.temperature_c if temperature_c is None else temperature_c,
        )


@dataclass(frozen=True)
class _Common:
    directions: str = "both"  # "both", "fwd" or "bwd"
    until_converged: bool = False  # stop once the harmonic estimate changes less than `tolerance`
    tolerance: float = 0.02  # relative RMS change of the estimated cogging between passes
    noise_budget: float = NOISE_BUDGET  # ... or relative standard error of one pass's estimate
    max_order: int = 252  # highest cogging order to resolve (mechanical cycles per revolution)
    move_speed_rad_s: float = 1.0  # speed of moves that are not measurements
    sample_rate_hz: float | None = None  # recorded (and averaged) sample rate; None: every control cycle
    limits: SafetyLimits = field(default_factory=lambda: SafetyLimits(1.0, 0.5, 80.0))

    name: ClassVar[str]

    def _check_common(self) -> None:
        if self.directions not in DIRECTIONS:
            raise InputError(f"--directions: must be one of {', '.join(DIRECTIONS)}, got {self.directions!r}")
        _positive("--tolerance", self.tolerance)
        _positive("noise budget", self.noise_budget)
        if self.max_order < 1:
            raise InputError(f"--max-order: must be >= 1, got {self.max_order}")
        _positive("--move-speed", self.move_speed_rad_s)
        if self.sample_rate_hz is not None:
            _positive("--sample-rate", self.sample_rate_hz)
        _positive("--effort-limit", self.limits.effort)
        _positive("--position-error-limit", self.limits.position_error_rad)
        _positive("--temperature-limit", self.limits.temperature_c)

    @property
    def direction_signs(self) -> tuple[int, ...]:
        return DIRECTIONS[self.directions]

    def as_dict(self) -> dict[str, Any]:
        """The ``method`` metadata: the method name and every parameter."""
        out: dict[str, Any] = {"name": self.name}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = dataclasses.asdict(value) if f.name == "limits" else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Settings back from a recording's ``method`` metadata."""
        names = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in names}
        try:
            values["limits"] = SafetyLimits(**data["limits"])
            return cls(**values)
        except (KeyError, TypeError) as exc:
            raise InputError(f"recording method parameters are incomplete ({exc})") from None


@dataclass(frozen=True)
class HoldSettings(_Common):
    """Piccoli & Yim's position hold: hold ``points`` angles over one revolution in each direction.

    With ``passes`` > 1 the grid is visited in interleaved subsets (every ``passes``-th point,
    in bit-reversed order), so the estimate refines pass by pass and ``until_converged`` can
    stop before the whole grid is done.
    """

    name: ClassVar[str] = "hold"
    points: int = 1024  # grid size N: commanded angles 2*pi*k/N
    passes: int = 1
    approach_speed_rad_s: float = 0.5  # ramp onto each point ...
    creep_speed_rad_s: float = 0.03  # ... ending with a creep at this speed ...
    creep_s: float = 0.15  # ... for this long (or the whole step if shorter), plus any grid steps beyond the first
    settle_velocity_rad_s: float = 0.1  # |mean velocity| over the dwell below this ...
    settle_position_rad: float = 0.0015  # ... and |mean setpoint - angle| below this ...
    dwell_s: float = 0.01  # ... for this long: settled
    timeout_s: float = 0.5  # per attempt; a point is retried once, then marked bad
    average_s: float = 0.03  # averaging window once settled (longer lets the integrator drift in the friction band)
    check_s: float = 0.005  # how often the settle criterion is evaluated

    def __post_init__(self):
        self._check_common()
        if self.points < 2:
            raise InputError(f"--points: must be >= 2, got {self.points}")
        if self.passes < 1 or self.points % self.passes:
            raise InputError(f"--passes: must be >= 1 and divide --points ({self.points}), got {self.passes}")
        if self.until_converged and self.passes < 2:
            raise InputError("--until-converged needs --passes >= 2 (the estimate is compared between passes)")
        for flag, value in (("--approach-speed", self.approach_speed_rad_s), ("--creep-speed", self.creep_speed_rad_s),
                            ("--creep", self.creep_s),
                            ("--settle-velocity", self.settle_velocity_rad_s), ("--settle-position", self.settle_position_rad),
                            ("--dwell", self.dwell_s), ("--timeout", self.timeout_s), ("--average", self.average_s),
                            ("check interval", self.check_s)):
            _positive(flag, value)
        if self.timeout_s < self.dwell_s:
            raise InputError(f"--timeout ({self.timeout_s:g} s) must be at least --dwell ({self.dwell_s:g} s)")

    @property
    def step_rad(self) -> float:
        """One grid step [rad]: every approach ends with one (a pass of an interleaved grid moves ``passes``)."""
        return 2 * math.pi / self.points

    @classmethod
    def for_profile(cls, profile: Profile, *, until_converged: bool = False, limits: SafetyLimits | None = None,
                    **overrides: Any) -> HoldSettings:
        """Defaults for a motor: N >= 4x the highest order, settle thresholds from the encoder."""
        max_order = overrides.pop("max_order", None) or profile.motor.expected_max_order
        count_rad = 2 * math.pi / profile.encoder.cpr
        values: dict[str, Any] = dict(
            points=default_points(max_order),
            passes=4 if until_converged else 1,
            settle_position_rad=4 * count_rad,
            # above the velocity estimate's noise averaged over a dwell (it grows as counts get coarser)
            settle_velocity_rad_s=0.1 * math.sqrt(16384 / profile.encoder.cpr),
            sample_rate_hz=HOLD_SAMPLE_RATE_HZ,
        )
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(max_order=max_order, until_converged=until_converged,
                   limits=limits or SafetyLimits.for_profile(profile), **values)


@dataclass(frozen=True)
class SweepSettings(_Common):
    """Constant-velocity sweep: ``revolutions`` passes, each one revolution forward then back.

    The rotor follows a position setpoint moving at ``speed_rad_s``; a run-up of
    ``runup_s`` at speed before and after each revolution keeps the turnaround transients
    out of the measured window. Every control sample is recorded.
    """

    name: ClassVar[str] = "sweep"
    speed_rad_s: float = 0.25
    revolutions: int = 1
    runup_s: float = 0.3
    chunk_s: float = 0.25  # samples are streamed, checked and written this many seconds at a time
    # then one revolution each way the sweep ran at this speed [rad/s] (the speed probe: collect.sweep); None: none
    probe_speed_rad_s: float | None = None

    def __post_init__(self):
        self._check_common()
        _positive("--speed", self.speed_rad_s)
        if self.probe_speed_rad_s is not None:
            _positive("--probe-speed", self.probe_speed_rad_s)
            if self.probe_speed_rad_s < MIN_PROBE_SPEED_RATIO * self.speed_rad_s:
                raise InputError(f"--probe-speed: must be at least {MIN_PROBE_SPEED_RATIO:g} x the sweep speed "
                                 f"({self.speed_rad_s:g} rad/s), got {self.probe_speed_rad_s:g}")
        if self.revolutions < 1:
            raise InputError(f"--revolutions: must be >= 1, got {self.revolutions}")
        _positive("--runup", self.runup_s)
        _positive("chunk", self.chunk_s)

    @classmethod
    def for_profile(cls, profile: Profile, *, gains: Gains | None = None, until_converged: bool = False,
                    limits: SafetyLimits | None = None, speed_probe: bool = False,
                    **overrides: Any) -> SweepSettings:
        """``speed_probe``: a calibration sweep (collect's, calibrate's), which ends with a speed
        probe at PROBE_SPEED_RATIO x its speed where the motor has an order at which ripple grows
        with speed (6 or 12 x pole pairs) that is no multiple of LCM(slots, poles)
        (``probe_speed_rad_s=None`` given: none). Where all are (drone1306: 36 and 72), none by
        default: at its calibration speeds (1.1-1.3 rad/s, probe at twice that) the sweep correction
        changes between the speeds at the cogging's multiples by 3-6 x its noise, so the fit cannot
        test them (:func:`mavcal.analysis.speed.correction_consistent`); at 0.5 rad/s it can
        (``--probe-speed 1``: the model error 0.64-0.88 x, units 0-5)."""
        max_order = overrides.pop("max_order", None) or profile.motor.expected_max_order
        values: dict[str, Any] = dict(speed_rad_s=default_sweep_speed(profile, gains),
                                      revolutions=4 if until_converged else 1)
        probe_given = "probe_speed_rad_s" in overrides
        values.update({k: v for k, v in overrides.items() if v is not None})
        m = profile.motor
        if speed_probe and not probe_given and any(k % m.cogging_fundamental
                                                   for k in speed_orders(m.poles, 2 * m.cogging_fundamental)):
            values["probe_speed_rad_s"] = PROBE_SPEED_RATIO * values["speed_rad_s"]
        return cls(max_order=max_order, until_converged=until_converged,
                   limits=limits or SafetyLimits.for_profile(profile), **values)


def default_points(max_order: int) -> int:
    """Hold grid size: at least 4x the highest order to resolve, rounded up to a power of two."""
    return 1 << max(3, math.ceil(math.log2(4 * max_order)))


def known_gains(device: Device) -> Gains | None:
    """The device's controller gains, or None if it cannot report them (the profile's apply)."""
    try:
        return device.gains()
    except DeviceUnsupported:
        return None


def velocity_bandwidth_rad_s(profile: Profile, gains: Gains | None = None) -> float | None:
    """Velocity-loop crossover ``vel_gain * Kt / J`` [rad/s]: how fast the controller rejects a
    torque disturbance. Above it the rotor's inertia, not the controller, absorbs cogging.
    None when the profile lacks what it takes (gain, Kt, inertia; bus voltage and R for duty)."""
    m = profile.motor
    vel_gain = gains.vel_gain if gains is not None else profile.controller.vel_gain_a_s_per_rad
    unit = profile.controller.effort_unit
    if unit == "Nm":
        nm_per_effort = 1.0
    elif m.kt_nm_per_a is None:
        return None
    elif unit == "A":
        nm_per_effort = m.kt_nm_per_a
    elif profile.driver.bus_voltage_v and m.phase_resistance_ohm:  # duty: volts per duty over R gives amps
        nm_per_effort = profile.driver.bus_voltage_v / m.phase_resistance_ohm * m.kt_nm_per_a
    else:
        return None
    if vel_gain is None or not m.inertia_kg_m2:
        return None
    return vel_gain * nm_per_effort / m.inertia_kg_m2


def _inertial_speed(profile: Profile, gains: Gains | None, share: float) -> float | None:
    """Speed [rad/s] at which the inertial share of the measured cogging is ``share``.

    Order-k cogging at speed v is a disturbance at k*v rad/s; the controller delivers a
    fraction 1/(1 + j k v / wc) of it and the rotor's inertia the rest (speed ripple). After
    averaging forward and backward the phase error cancels to first order and the amplitude
    loss is about (k v / wc)^2, so over harmonics a_k the RMS share is
    sqrt(sum a_k^2 (k v/wc)^4 / sum a_k^2); this solves it for ``share``. The harmonics are
    the ideal motor's, from the real-motor part of the profile only (the simulator's [sim]
    amplitudes are never read): the first three multiples m of LCM(slots, poles), amplitude
    falling as m**-COGGING_MULTIPLE_FALLOFF. None when the bandwidth is unknown.
    """
    wc = velocity_bandwidth_rad_s(profile, gains)
    if wc is None:
        return None
    m = np.arange(1, 4, dtype=float)
    weight = m ** (-2 * COGGING_MULTIPLE_FALLOFF)  # a_m^2
    order = profile.motor.cogging_fundamental * (np.sum(weight * m**4) / np.sum(weight)) ** 0.25
    return float(wc * math.sqrt(share) / order)


def _clamped(speed: float | None) -> float:
    """Within SWEEP_SPEED_RANGE_RAD_S (FALLBACK_SWEEP_SPEED_RAD_S when unknown); two significant
    figures, rounded down."""
    low, high = SWEEP_SPEED_RANGE_RAD_S
    return round_down(min(max(FALLBACK_SWEEP_SPEED_RAD_S if speed is None else speed, low), high))


def round_down(speed: float) -> float:
    """``speed`` (> 0) to two significant figures, rounded down: a limit stays a limit."""
    digits = 1 - math.floor(math.log10(speed))
    return math.floor(speed * 10**digits) / 10**digits


def default_sweep_speed(profile: Profile, gains: Gains | None = None) -> float:
    """Sweep speed [rad/s] keeping the raw (uncorrected) inertial share of the measured
    cogging at SWEEP_INERTIAL_ERROR: for data used without a dynamics correction."""
    return _clamped(_inertial_speed(profile, gains, SWEEP_INERTIAL_ERROR))


def calibration_sweep_speed(profile: Profile, gains: Gains | None = None) -> float:
    """Sweep speed [rad/s] of ``calibrate``: from the velocity-loop bandwidth and the encoder.

    The fit removes the inertial term, so the speed may be where the uncorrected share is
    CORRECTED_INERTIAL_SHARE x (cpr / 16384): what the correction leaves grows with the speed
    and with the encoder's count size. Never below MIN_CALIBRATION_SPEED_RAD_S.
    """
    share = CORRECTED_INERTIAL_SHARE * min(1.0, profile.encoder.cpr / REFERENCE_CPR)
    speed = _inertial_speed(profile, gains, share)
    return _clamped(MIN_CALIBRATION_SPEED_RAD_S if speed is None else max(MIN_CALIBRATION_SPEED_RAD_S, speed))


def _positive(flag: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"{flag}: must be a positive number, got {value!r}")
