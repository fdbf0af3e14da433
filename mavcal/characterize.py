"""``characterize``: torque ripple against PWM frequency, decomposed into its causes.

At each PWM frequency (set while the bridge is off): the current sensor's noise with the
bridge off, constant-velocity runs both ways at a slow speed (cogging, friction: the
controller follows them) and at a fast one (dead time, PWM current ripple: in the current the
controller did not command); then runs at several speeds give friction against speed.
:func:`measure` drives the device into :class:`Measurements` (saved as ``.npz``), :func:`analyze`
hands them to :mod:`mavcal.analysis.ripple` (no device: re-runnable offline). The device's PWM
frequency is put back on every exit path, and every run disarms when it ends, however it ends.
"""

from __future__ import annotations

import io
import json
import math
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .analysis import ripple
from .analysis.document import json_ready
from .collect.safety import SafetyMonitor
from .collect.settings import SafetyLimits, default_sweep_speed
from .device import Capability, ControlMode, Device, DeviceError, DeviceUnsupported, DriverParameter
from .errors import InputError
from .fileio import atomic_write
from .harmonics import predicted_orders
from .profiles import Profile
from .progress import Progress

SCHEMA = "mavcal.characterize-result"
VERSION = 1
PWM = DriverParameter.PWM_FREQUENCY_HZ
CHUNK_S = 0.25  # samples are streamed and safety-checked this many seconds at a time
RAMP_STEPS = 20
# Slow and friction runs are recorded at this rate (cogging at the slow speed is below ~20 Hz);
# fast runs keep every control cycle (the current loop's lag and the broadband ripple need them).
SLOW_SAMPLE_RATE_HZ = 1000.0


@dataclass(frozen=True)
class CharacterizeSettings:
    """What ``characterize`` runs. Speeds in rad/s, times in s of device time."""

    pwm_frequencies_hz: tuple[float, ...]
    slow_speed_rad_s: float | None = None  # None: the profile's calibration sweep speed
    fast_speed_rad_s: float | None = None  # None: see default_fast_speed
    slow_revolutions: int = 1  # per direction, per frequency
    fast_s: float = 4.0  # per direction, per frequency
    noise_s: float = 1.0  # bridge off, per frequency (the sensor's noise floor, subtracted in quadrature)
    ramp_s: float = 0.3  # speed ramps before and after each run
    friction_speeds_rad_s: tuple[float, ...] | None = None  # None: default_friction_speeds; () skips
    load_nm: float | None = None  # known gravity load amplitude (m g l): Kt from it
    pwm_range_hz: tuple[float, float] | None = None  # allowed for the recommendation; None: the swept range
    switching_weight: float = 0.0  # relative cost per 100 kHz (switching losses)

    def __post_init__(self):
        freqs = self.pwm_frequencies_hz
        if len(freqs) < 2 or len(set(freqs)) != len(freqs):
            raise InputError("--pwm-frequencies: give at least two different frequencies")
        for name, value in [("--pwm-frequencies", f) for f in freqs] + [
                ("--slow-speed", self.slow_speed_rad_s), ("--fast-speed", self.fast_speed_rad_s),
                ("--fast-time", self.fast_s), ("noise time", self.noise_s), ("ramp time", self.ramp_s),
                ("--load-torque", self.load_nm)] + [("--friction-speeds", v) for v in self.friction_speeds_rad_s or ()]:
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"{name}: must be a positive number, got {value!r}")
        if self.slow_revolutions < 1:
            raise InputError(f"--slow-revolutions: must be >= 1, got {self.slow_revolutions}")
        if self.friction_speeds_rad_s and len(self.friction_speeds_rad_s) < 2:
            raise InputError("--friction-speeds: give at least two speeds (or none to skip)")
        if self.pwm_range_hz is not None:
            lo, hi = self.pwm_range_hz
            if not (0 < lo < hi and math.isfinite(hi)):
                raise InputError(f"--pwm-range: must be LOW,HIGH with 0 < LOW < HIGH, got {lo:g},{hi:g}")
        if not (math.isfinite(self.switching_weight) and self.switching_weight >= 0):
            raise InputError(f"--switching-weight: must be >= 0, got {self.switching_weight!r}")


def default_fast_speed(profile: Profile) -> float:
    """The fast run's speed [rad/s]: back-EMF takes at most half the phase voltage (current
    headroom stays), and 6x the electrical frequency stays within the current loop's bandwidth
    (where the dead-time residual grows with speed); two significant figures."""
    m, d = profile.motor, profile.driver
    if m.kt_nm_per_a is None:
        raise InputError(f"profile {profile.name}: characterize needs the torque constant (motor.kt) to report Nm "
                         "and to pick the fast speed")
    emf_limited = 0.5 * d.bus_voltage_v / math.sqrt(3.0) * 1.5 / m.kt_nm_per_a
    loop_limited = 2 * math.pi * profile.controller.current_bandwidth_hz / (6 * m.pole_pairs)
    speed = min(emf_limited, loop_limited)
    digits = 1 - math.floor(math.log10(speed))
    return math.floor(speed * 10**digits) / 10**digits


def default_friction_speeds(slow: float, fast: float, count: int = 6) -> tuple[float, ...]:
    """``count`` speeds spaced evenly in log from the slow to the fast speed [rad/s]."""
    return tuple(float(f"{v:.2g}") for v in np.geomspace(slow, fast, count))


@dataclass
class CharacterizeResult:
    document: dict[str, Any]
    decompositions: list[ripple.Decomposition] = field(repr=False)
    model: ripple.RippleModel

    @property
    def recommended_pwm_hz(self) -> float:
        return float(self.document["recommended_pwm_hz"])

    def save(self, path: str | Path) -> Path:
        return atomic_write(path, json.dumps(self.document, indent=2) + "\n")


@contextmanager
def pwm_frequency_restored(device: Device):
    """Read the PWM frequency now (DeviceUnsupported if the device cannot: nothing has moved)
    and set it back however the block ends."""
    original = device.driver_parameter(PWM)
    try:
        yield original
    finally:
        device.disarm()
        try:
            device.set_driver_parameter(PWM, original)
        except DeviceError as exc:
            raise DeviceError(f"could not restore the PWM frequency to {original:g} Hz ({exc}): "
                              "set it on the driver by hand") from exc


@dataclass
class Measurements:
    """Everything ``characterize`` measured, enough to analyze it again offline: per PWM
    frequency the bridge-off current [A] and the slow and fast runs both ways (arrays in A,
    mechanical rad), then the friction runs per speed; ``meta`` says how (speeds, loop rate,
    device, original PWM frequency)."""

    pwm_hz: list[float] = field(default_factory=list)
    noise_a: list[np.ndarray] = field(default_factory=list, repr=False)
    slow: list[list[dict]] = field(default_factory=list, repr=False)
    fast: list[list[dict]] = field(default_factory=list, repr=False)
    device_time_s: list[float] = field(default_factory=list)
    friction: list[tuple[float, list[dict]]] = field(default_factory=list, repr=False)
    friction_time_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        """One compressed ``.npz``: arrays under ``f{i}/{slow|fast}/{j}/{name}``, ``f{i}/noise``,
        ``v{i}/{j}/{name}`` (friction) and the JSON ``meta``."""
        arrays = {"meta": np.array(json.dumps(json_ready(self.meta | {"pwm_hz": self.pwm_hz,
                                                                       "device_time_s": self.device_time_s,
                                                                       "friction_speeds_rad_s": [v for v, _ in self.friction],
                                                                       "friction_time_s": self.friction_time_s})))}
        for i in range(len(self.pwm_hz)):
            arrays[f"f{i}/noise"] = self.noise_a[i]
            for kind in ("slow", "fast"):
                for j, run in enumerate(getattr(self, kind)[i]):
                    arrays.update({f"f{i}/{kind}/{j}/{k}": v for k, v in run.items()})
        for i, (_, runs) in enumerate(self.friction):
            for j, run in enumerate(runs):
                arrays.update({f"v{i}/{j}/{k}": v for k, v in run.items()})
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return atomic_write(path, buffer.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Measurements:
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                keys = set(data.files)

                def runs(prefix: str) -> list[dict]:
                    return [{k.rsplit("/", 1)[1]: data[k] for k in sorted(keys) if k.startswith(f"{prefix}/{j}/")}
                            for j in (0, 1)]

                m = cls(pwm_hz=meta.pop("pwm_hz"), device_time_s=meta.pop("device_time_s"),
                        friction_time_s=meta.pop("friction_time_s"))
                for i in range(len(m.pwm_hz)):
                    m.noise_a.append(data[f"f{i}/noise"])
                    m.slow.append(runs(f"f{i}/slow"))
                    m.fast.append(runs(f"f{i}/fast"))
                m.friction = [(v, runs(f"v{i}")) for i, v in enumerate(meta.pop("friction_speeds_rad_s"))]
                m.meta = meta
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"{path}: not a characterize measurement file ({exc})") from None
        return m


def characterize(device: Device, profile: Profile, settings: CharacterizeSettings,
                 progress: Progress | None = None) -> CharacterizeResult:
    """Measure and decompose the ripple at each PWM frequency on the open ``device``."""
    return analyze(measure(device, profile, settings, progress), profile, settings)


def measure(device: Device, profile: Profile, settings: CharacterizeSettings,
            progress: Progress | None = None) -> Measurements:
    """Run the characterization on the open ``device`` (see the module docstring)."""
    progress = progress or Progress()
    info = device.info()
    for capability in (Capability.POSITION, Capability.STREAM):
        device.require(capability)
    if info.effort_unit not in ("A", "Nm"):
        raise DeviceUnsupported(f"{info.vendor} {info.model}: characterize needs an effort in A or Nm, "
                                f"the device reports {info.effort_unit}")
    effort_to_a = 1.0 / profile.motor.kt_nm_per_a if info.effort_unit == "Nm" else 1.0
    slow = settings.slow_speed_rad_s or default_sweep_speed(profile)
    fast = settings.fast_speed_rad_s or default_fast_speed(profile)
    friction_speeds = default_friction_speeds(slow, fast) if settings.friction_speeds_rad_s is None \
        else settings.friction_speeds_rad_s
    runner = _Runner(device, SafetyLimits.for_profile(profile), info.effort_unit, settings.ramp_s, effort_to_a)
    m = Measurements()
    with pwm_frequency_restored(device) as original_hz:
        plan = device.decimation(None)  # what "every cycle" is over this link: the fast runs' samples
        m.meta = {"original_pwm_hz": original_hz, "slow_speed_rad_s": slow, "fast_speed_rad_s": fast,
                  "loop_rate_hz": info.loop_rate_hz, "fast_cycles_per_sample": plan.cycles, "fast_boxcar": plan.boxcar, "device": info.as_dict(), "profile": profile.name,
                  "settings": asdict(settings)}
        for f in settings.pwm_frequencies_hz:  # all checked by the driver before anything is energized
            device.set_driver_parameter(PWM, f)
        for i, f in enumerate(settings.pwm_frequencies_hz):
            applied = device.set_driver_parameter(PWM, f)
            progress.begin(f"characterize: PWM {applied / 1e3:g} kHz ({i + 1}/{len(settings.pwm_frequencies_hz)})", 3)
            start = runner.device_time_s
            m.noise_a.append(device.stream(settings.noise_s)["current_a"])
            progress.advance(1, "sensor noise, bridge off")
            m.slow.append(runner.both_ways(slow, settings.slow_revolutions * 2 * math.pi / slow, SLOW_SAMPLE_RATE_HZ))
            progress.advance(2, f"slow runs at {slow:g} rad/s")
            m.fast.append(runner.both_ways(fast, settings.fast_s))
            progress.advance(3, f"fast runs at {fast:g} rad/s")
            m.pwm_hz.append(applied)
            m.device_time_s.append(runner.device_time_s - start + settings.noise_s)
            progress.end(f"device time {m.device_time_s[-1]:.1f} s")
        device.set_driver_parameter(PWM, original_hz)
        start = runner.device_time_s
        for v in friction_speeds:
            progress.note(f"characterize: friction at {v:g} rad/s")
            m.friction.append((v, runner.both_ways(v, max(2 * math.pi / v, 1.0), SLOW_SAMPLE_RATE_HZ)))
        m.friction_time_s = runner.device_time_s - start
    return m


def analyze(m: Measurements, profile: Profile, settings: CharacterizeSettings) -> CharacterizeResult:
    """Decompose each frequency's ripple, fit the model, and the extras (no device: re-runnable
    offline on saved measurements; ``settings`` gives the load and the recommendation's range
    and weight)."""
    fundamental = math.lcm(profile.motor.slots, profile.motor.poles)
    max_order = 3 * fundamental
    predicted = list(predicted_orders(profile.motor.slots, profile.motor.poles, max_order))
    # a known load's order 1 is not ripple: given (--load-torque), or a simulated arm the profile's [sim] carries
    load_order = settings.load_nm is not None or (profile.sim is not None and profile.sim.load.gravity_moment_kg_m > 0)

    def mechanical(runs):
        return ripple.mechanical_ripple(*_joined(runs, "effort_a"), predicted, fundamental, max_order, load_order)

    loop, cycles = m.meta["loop_rate_hz"], int(m.meta["fast_cycles_per_sample"])
    rows, decompositions = [], []
    for f, noise, slow_runs, fast_runs, time_s in zip(m.pwm_hz, m.noise_a, m.slow, m.fast, m.device_time_s):
        uncommanded = [ripple.uncommanded_current(r["current_a"], r["command_a"], loop / cycles,
                                                  profile.controller.current_bandwidth_hz) for r in fast_runs]
        angle = np.concatenate([r["angle_rad"] for r in fast_runs])
        mech = mechanical(slow_runs)
        drv = ripple.driver_ripple(angle, np.concatenate(uncommanded), profile.motor.pole_pairs, float(np.std(noise)),
                                   noise.size, boxcar_cycles=cycles if m.meta["fast_boxcar"] else 1,
                                   speed_rad_s=m.meta["fast_speed_rad_s"], loop_rate_hz=loop)
        decompositions.append(ripple.decompose(f, mech, drv))
        rows.append({"mech": mech, "drv": drv, "device_time_s": time_s,
                     "bus_voltage_v": float(np.mean(fast_runs[0]["bus_voltage_v"]))})
    friction_rows = [(v, mechanical(runs).friction) for v, runs in m.friction]
    model = ripple.fit_ripple_model(decompositions)
    document = _document(profile, settings, m, decompositions, model, rows, friction_rows, fundamental)
    return CharacterizeResult(json_ready(document), decompositions, model)


class _Runner:
    """Constant-velocity runs: armed in position mode, ramped up, run, ramped down, disarmed."""

    def __init__(self, device: Device, limits: SafetyLimits, effort_unit: str, ramp_s: float, effort_to_a: float):
        self.device, self.limits, self.effort_unit = device, limits, effort_unit
        self.ramp_s, self.effort_to_a = ramp_s, effort_to_a
        self.device_time_s = 0.0

    def both_ways(self, speed: float, duration_s: float, rate_hz: float | None = None) -> list[dict[str, np.ndarray]]:
        return [self.run(direction * speed, duration_s, rate_hz) for direction in (1, -1)]

    def run(self, velocity: float, duration_s: float, rate_hz: float | None = None) -> dict[str, np.ndarray]:
        """One run at ``velocity`` for ``duration_s`` after the ramp, at ``rate_hz`` (None: every cycle)."""
        device, monitor = self.device, SafetyMonitor(self.limits, self.effort_unit)
        device.set_mode(ControlMode.POSITION)
        device.arm()
        try:
            setpoint = float(device.read_state()["setpoint_rad"])
            setpoint = self._ramp(setpoint, 0.0, velocity, monitor)
            chunks = []
            left = duration_s
            while left > 1e-9:
                chunks.append(self._stream(min(CHUNK_S, left), monitor, rate_hz))
                left -= CHUNK_S
            samples = np.concatenate(chunks)
            self._ramp(float(samples["setpoint_rad"][-1]), velocity, 0.0, monitor)
        finally:
            device.disarm()
        return {"angle_rad": samples["angle_rad"], "direction": np.full(samples.size, np.sign(velocity)),
                "effort_a": samples["effort"] * self.effort_to_a, "current_a": samples["current_a"],
                "command_a": (samples["effort"] + samples["feedforward"]) * self.effort_to_a,
                "bus_voltage_v": samples["bus_voltage_v"]}

    def _ramp(self, setpoint: float, v0: float, v1: float, monitor: SafetyMonitor) -> float:
        for step in range(1, RAMP_STEPS + 1):
            self.device.command_position(setpoint, v0 + (v1 - v0) * step / RAMP_STEPS)
            setpoint = float(self._stream(self.ramp_s / RAMP_STEPS, monitor)["setpoint_rad"][-1])
        return setpoint

    def _stream(self, duration_s: float, monitor: SafetyMonitor, rate_hz: float | None = None) -> np.ndarray:
        samples = self.device.stream(duration_s, rate_hz)
        monitor.check(samples)
        self.device_time_s += duration_s
        return samples


def _joined(runs: list[dict[str, np.ndarray]], value: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.concatenate([r[key] for r in runs]) for key in ("angle_rad", value, "direction"))


def _document(profile, settings, m: Measurements, decompositions, model, rows, friction_rows,
              fundamental) -> dict[str, Any]:
    """characterize.json: every ripple figure in Nm (Kt from the load if given, else the profile)."""
    fit0 = rows[0]["mech"].fit
    kt = ripple.kt_from_load(fit0, settings.load_nm) if settings.load_nm else \
        ripple.Estimate(profile.motor.kt_nm_per_a, 0.0)
    scaled = [d.scaled(kt.value) for d in decompositions]
    f = np.array([d.pwm_hz for d in decompositions])
    measured = np.array([d.ripple_rms for d in scaled])
    lo, hi = settings.pwm_range_hz or (float(f.min()), float(f.max()))
    recommended = model.recommend(lo, hi, settings.switching_weight)
    v_bus = float(np.mean([r["bus_voltage_v"] for r in rows]))
    slow, fast = m.meta["slow_speed_rad_s"], m.meta["fast_speed_rad_s"]
    leak = ripple.current_loop_leak(profile.motor.pole_pairs, fast, profile.controller.current_bandwidth_hz)
    params = {"constant_rms_nm": model.constant_rms.scaled(kt.value),
              "dead_time_nm_per_hz": model.dead_time_per_hz.scaled(kt.value),
              "current_ripple_nm_hz": model.current_ripple_hz.scaled(kt.value),
              "deadtime_effective_s": ripple.effective_deadtime_s(model, v_bus, profile.motor.phase_resistance_ohm, leak),
              "inductance_effective_h": ripple.effective_inductance_h(model, v_bus)}
    ecc = ripple.eccentricity_from_sidebands(fit0, fundamental)
    friction = None
    if friction_rows:
        speeds = np.array([v for v, _ in friction_rows])
        fr = ripple.friction_vs_speed(speeds, np.array([e.value for _, e in friction_rows]),
                                      np.array([e.stderr for _, e in friction_rows]))
        friction = {"speeds_rad_s": speeds, "friction_nm": [e.value * kt.value for _, e in friction_rows],
                    "friction_stderr_nm": [e.stderr * kt.value for _, e in friction_rows],
                    "coulomb_nm": fr.coulomb.scaled(kt.value).as_dict(),
                    "viscous_nm_s_per_rad": fr.viscous_per_rad_s.scaled(kt.value).as_dict(),
                    "stribeck_excess_nm": fr.stribeck_excess.scaled(kt.value).as_dict() if fr.stribeck_excess else None,
                    "stribeck_velocity_rad_s": fr.stribeck_velocity_rad_s.as_dict() if fr.stribeck_velocity_rad_s else None,
                    "device_time_s": m.friction_time_s}
        if fr.stribeck_excess is None:
            friction["note"] = f"Stribeck terms not resolved at these speeds (lowest {speeds.min():g} rad/s)"
    return {
        "schema": SCHEMA,
        "version": VERSION,
        "unit": "Nm",
        "kt_nm_per_a": kt.as_dict() | {"source": "load" if settings.load_nm else "profile"},
        "pwm_sweep": [{"pwm_hz": d.pwm_hz, "ripple_rms": d.ripple_rms,
                       "components": {n: c.value for n, c in d.components.items()},
                       "uncertainties": {n: c.stderr for n, c in d.components.items()},
                       "sensor_noise_rms_a": r["drv"].sensor_noise_rms, "device_time_s": r["device_time_s"]}
                      for d, r in zip(scaled, rows)],
        "model": {"law": "total^2 = constant^2 + (dead_time_per_hz f)^2 + (current_ripple_hz / f)^2",
                  "params": {k: e.value for k, e in params.items()},
                  "uncertainties": {k: e.stderr for k, e in params.items()},
                  "r2": model.r2, "total_nm": model.total(f) * kt.value},
        "recommended_pwm_hz": recommended,
        "measured_minimum_pwm_hz": float(f[int(np.argmin(measured))]),
        "allowed_range_hz": [lo, hi],
        "switching_weight": settings.switching_weight,
        "friction_vs_speed": friction,
        "encoder_eccentricity_rad": ecc.as_dict() | {"order": fundamental},
        "speeds_rad_s": {"slow": slow, "fast": fast},
        "device_time_s": sum(m.device_time_s) + m.friction_time_s,
        "provenance": {"mavcal": __version__, "profile": profile.name, "device": m.meta["device"],
                       "original_pwm_hz": m.meta["original_pwm_hz"], "measured_with": m.meta["settings"],
                       "analysis": {"load_nm": settings.load_nm, "pwm_range_hz": settings.pwm_range_hz,
                                    "switching_weight": settings.switching_weight}},
    }
