"""The simulated driver firmware: one motor unit, its controllers, table and faults.

:class:`SimMotor` is what the ``sim://`` device and the protocol servers drive. It keeps its
own simulated clock; nothing here reads wall-clock time.
"""

from __future__ import annotations

import math

import numpy as np

from ..device.values import SAMPLE_DTYPE
from ..profiles import Profile
from . import kernel as k
from .unit import UnitTruth, draw_unit

MAX_TABLE_SIZE = 16384  # entries the simulated firmware's compensation table holds
SETTLE_S = 3.0  # simulated seconds the unpowered rotor is left to come to rest before time zero
# What the simulated driver accepts: PWM frequency [Hz], dead time [s], and the share of each
# PWM period the two dead-time edges may take.
PWM_FREQUENCY_RANGE_HZ = (4_000.0, 200_000.0)
DEADTIME_RANGE_S = (0.0, 2e-6)
MAX_DEADTIME_DUTY = 0.1


def samples_from_rows(rows: np.ndarray) -> np.ndarray:
    """Kernel output rows (``kernel.O_*``) -> device sample records of ``SAMPLE_DTYPE``:
    the one conversion the in-process device and the protocol servers share."""
    samples = np.empty(len(rows), SAMPLE_DTYPE)
    samples["time_s"] = rows[:, k.O_TIME]
    samples["angle_rad"] = rows[:, k.O_ANGLE]
    samples["velocity_rad_s"] = rows[:, k.O_VELOCITY]
    samples["effort"] = rows[:, k.O_EFFORT]
    samples["current_a"] = rows[:, k.O_CURRENT]
    samples["bus_voltage_v"] = rows[:, k.O_VBUS]
    samples["temperature_c"] = rows[:, k.O_TEMP]
    samples["faults"] = rows[:, k.O_FAULT].astype(np.uint32)
    samples["setpoint_rad"] = rows[:, k.O_SETPOINT]
    samples["feedforward"] = rows[:, k.O_FEEDFORWARD]
    return samples


class SimMotor:
    """A simulated motor + driver. ``seed`` picks the noise sequence, ``unit`` the motor."""

    def __init__(self, profile: Profile, unit: int = 0, seed: int = 0):
        self.profile = profile
        self.truth: UnitTruth = draw_unit(profile, unit)
        self.seed = seed
        self.dt_s = 1.0 / profile.controller.loop_rate_hz
        self._pwm_frequency_hz = profile.require_sim().driver.pwm_frequency_hz
        self._deadtime_s = profile.require_sim().driver.deadtime_s
        self._params = self._build_params()
        self._state = np.zeros(k.N_STATE)
        self._state[k.S_TEMP] = profile.require_sim().thermal.ambient_c
        self._state[k.S_STUCK] = 1.0
        # Start at a unit-specific resting angle, already estimated by the PLL; a gravity-loaded
        # arm hangs near its stable equilibrium (holding torque m*g*l*cos(angle + phase) = 0,
        # restoring) instead of being dropped from anywhere.
        rng = np.random.default_rng([seed, unit, 7])
        start = rng.uniform(0.0, 2.0 * math.pi)
        if self.truth.gravity_torque_nm > 0:
            start = -0.5 * math.pi - self.truth.gravity_phase_rad + rng.uniform(-0.2, 0.2)
        self._state[k.S_THETA] = start
        self._state[k.S_POS_EST] = float(self.truth.encoder_angle(start))
        # generator states: [0] noise, [1] PWM carrier phase (see kernel.run)
        self._rng = np.array([np.uint64(seed * 1_000_003 + unit * 7919 + 12345),
                              np.uint64(seed * 1_000_033 + unit * 7927 + 54321)], dtype=np.uint64)
        self._cog = (
            self.truth.cogging_orders.astype(np.float64),
            self.truth.cogging_amplitudes_nm.astype(np.float64),
            self.truth.cogging_phases_rad.astype(np.float64),
        )
        self._table = np.zeros(2)
        self._last = np.zeros((1, k.N_OUT))
        # Let the unpowered rotor come to rest (a detent, or the arm hanging), then start the clock at zero.
        settle = int(round(SETTLE_S / self.dt_s))
        self.run_steps(settle, decimation=settle)
        self._state[k.S_TIME] = 0.0
        self.run_steps(1)

    def _build_params(self) -> np.ndarray:
        pr, t = self.profile, self.truth
        c, sim = pr.controller, pr.require_sim()
        d, vbus = sim.driver, pr.driver.bus_voltage_v
        p = np.zeros(k.N_PARAM)
        p[k.P_DT] = self.dt_s
        p[k.P_INERTIA] = pr.motor.inertia_kg_m2
        p[k.P_KT] = t.kt_nm_per_a
        p[k.P_MAGNET_TC] = pr.motor.magnet_temp_coeff_per_k
        p[k.P_R0] = pr.motor.phase_resistance_ohm
        p[k.P_RTH] = sim.thermal.thermal_resistance_k_per_w
        p[k.P_CTH] = sim.thermal.thermal_capacitance_j_per_k
        p[k.P_TAMB] = sim.thermal.ambient_c
        p[k.P_STICTION] = t.stiction_nm
        p[k.P_COULOMB] = t.coulomb_nm
        p[k.P_VISCOUS] = t.viscous_nm_s_per_rad
        p[k.P_STRIBECK] = sim.friction.stribeck_velocity_rad_s
        p[k.P_GRAVITY] = t.gravity_torque_nm
        p[k.P_GRAVITY_PHASE] = t.gravity_phase_rad
        p[k.P_CPR] = pr.encoder.cpr
        p[k.P_ENC_NOISE] = sim.encoder.noise_counts
        p[k.P_ECC] = t.eccentricity_rad
        p[k.P_ECC_PHASE] = t.eccentricity_phase_rad
        # PLL gains as motor firmware sets them: critically damped at the given bandwidth.
        bw = 2.0 * math.pi * c.vel_estimator_bandwidth_hz
        p[k.P_PLL_KP] = 2.0 * bw
        p[k.P_PLL_KI] = bw * bw
        p[k.P_CURRENT_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * c.current_bandwidth_hz * self.dt_s)
        p[k.P_CURRENT_BW] = 2.0 * math.pi * c.current_bandwidth_hz
        p[k.P_CURRENT_LIMIT] = pr.limits.current_a
        p[k.P_OC_TRIP] = pr.limits.overcurrent_trip_a
        p[k.P_TEMP_LIMIT] = pr.limits.temperature_c
        p[k.P_POS_ERR_LIMIT] = pr.limits.position_error_rad
        p[k.P_POLE_PAIRS] = pr.motor.pole_pairs
        p[k.P_RIPPLE6] = d.torque_ripple_6x_fraction
        p[k.P_RIPPLE12] = d.torque_ripple_12x_fraction
        p[k.P_RIPPLE6_PHASE], p[k.P_RIPPLE12_PHASE] = t.ripple_phases_rad
        self._driver_params(p)
        p[k.P_CURRENT_NOISE] = d.current_noise_a
        p[k.P_VBUS] = vbus
        self.set_gains(c.pos_gain_per_s, c.vel_gain_a_s_per_rad, c.vel_integrator_gain_a_per_rad, p)
        return p

    def _driver_params(self, p: np.ndarray) -> None:
        """The parameters that follow the PWM frequency and dead time."""
        pr, d = self.profile, self.profile.require_sim().driver
        vbus = pr.driver.bus_voltage_v
        r, inductance, f_pwm = pr.motor.phase_resistance_ohm, pr.motor.phase_inductance_h, self._pwm_frequency_hz
        # Dead time: a voltage error V_bus * t_dead * f_pwm, seen as current through R.
        p[k.P_DEADTIME_A] = vbus * self._deadtime_s * f_pwm / r
        # PWM resolution: one duty step of voltage, dithered by the current loop; the
        # resulting current ripple is bounded by the winding's L over one PWM period.
        dv = vbus / d.pwm_resolution_counts
        p[k.P_PWM_DITHER_A] = 0.5 * min(dv / r, dv / (inductance * f_pwm))
        # PWM current ripple, half its peak-to-peak V_bus / (4 L f_pwm) (50 % duty, the worst case).
        p[k.P_PWM_RIPPLE_A] = vbus / (8.0 * inductance * f_pwm)

    # --- driver parameters --------------------------------------------------------------
    @property
    def pwm_frequency_hz(self) -> float:
        return self._pwm_frequency_hz

    @property
    def deadtime_s(self) -> float:
        return self._deadtime_s

    def set_driver(self, pwm_frequency_hz: float | None = None, deadtime_s: float | None = None) -> None:
        """Change the PWM frequency [Hz] and/or dead time [s]; ValueError (nothing changed)
        outside what the driver accepts."""
        f = self._pwm_frequency_hz if pwm_frequency_hz is None else float(pwm_frequency_hz)
        t = self._deadtime_s if deadtime_s is None else float(deadtime_s)
        lo, hi = PWM_FREQUENCY_RANGE_HZ
        if not lo <= f <= hi:
            raise ValueError(f"PWM frequency {f:g} Hz is outside {lo:g}..{hi:g} Hz")
        lo, hi = DEADTIME_RANGE_S
        if not lo <= t <= hi:
            raise ValueError(f"dead time {t:g} s is outside {lo:g}..{hi:g} s")
        if 2.0 * t * f > MAX_DEADTIME_DUTY:
            raise ValueError(f"dead time {t:g} s at {f:g} Hz takes more than {MAX_DEADTIME_DUTY:.0%} of the PWM period")
        self._pwm_frequency_hz, self._deadtime_s = f, t
        self._driver_params(self._params)

    # --- firmware commands ------------------------------------------------------------
    def set_gains(self, pos_gain: float, vel_gain: float, vel_integrator_gain: float, params=None) -> None:
        p = self._params if params is None else params
        p[k.P_POS_GAIN], p[k.P_VEL_GAIN], p[k.P_VEL_INT_GAIN] = pos_gain, vel_gain, vel_integrator_gain

    @property
    def gains(self) -> tuple[float, float, float]:
        p = self._params
        return float(p[k.P_POS_GAIN]), float(p[k.P_VEL_GAIN]), float(p[k.P_VEL_INT_GAIN])

    @property
    def armed(self) -> bool:
        return self._state[k.S_ARMED] > 0.5

    @property
    def mode(self) -> int:
        return int(self._state[k.S_MODE])

    @property
    def faults(self) -> int:
        return int(self._state[k.S_FAULT])

    @property
    def time_s(self) -> float:
        return float(self._state[k.S_TIME])

    def arm(self, mode: int) -> None:
        """Energize in ``mode``; the position setpoint starts where the rotor is."""
        s = self._state
        if s[k.S_FAULT] != 0:
            return
        s[k.S_MODE] = mode
        s[k.S_POS_SP] = s[k.S_POS_EST]
        s[k.S_VEL_SP] = 0.0
        s[k.S_EFFORT_SP] = 0.0
        s[k.S_VEL_INT] = 0.0
        s[k.S_MOVE_ON] = 0.0
        s[k.S_ARMED] = 1.0

    def disarm(self) -> None:
        self._state[k.S_ARMED] = 0.0
        self._state[k.S_VEL_INT] = 0.0

    def set_mode(self, mode: int) -> None:
        if self.armed:
            self.arm(mode)
        else:
            self._state[k.S_MODE] = mode

    def set_position(self, angle_rad: float, velocity_rad_s: float = 0.0, effort_ff: float = 0.0) -> None:
        s = self._state
        s[k.S_POS_SP], s[k.S_VEL_SP], s[k.S_EFFORT_SP] = angle_rad, velocity_rad_s, effort_ff
        s[k.S_MOVE_ON] = 0.0

    def move(self, target_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0) -> None:
        """Run the position setpoint from where it is to ``target_rad`` on the firmware's clock
        (cruise ``speed_rad_s`` > 0, acceleration limit ``accel_rad_s2``, 0 = none), ending
        exactly on the target; a later position command cancels it."""
        s = self._state
        s[k.S_MOVE_TARGET], s[k.S_MOVE_SPEED], s[k.S_MOVE_ACCEL] = target_rad, speed_rad_s, accel_rad_s2
        s[k.S_EFFORT_SP] = 0.0
        s[k.S_MOVE_ON] = 1.0

    def set_velocity(self, velocity_rad_s: float) -> None:
        self._state[k.S_MOVE_ON] = 0.0
        self._state[k.S_VEL_SP] = velocity_rad_s
        self._state[k.S_EFFORT_SP] = 0.0

    def set_effort(self, effort: float) -> None:
        self._state[k.S_EFFORT_SP] = effort

    def set_table(self, values: np.ndarray | None) -> None:
        self._table = np.zeros(2) if values is None else np.ascontiguousarray(values, dtype=np.float64)

    def set_compensation(self, enabled: bool) -> None:
        self._state[k.S_COMP_ON] = 1.0 if enabled else 0.0

    @property
    def compensation_enabled(self) -> bool:
        return self._state[k.S_COMP_ON] > 0.5

    def clear_faults(self) -> None:
        self._state[k.S_FAULT] = 0.0

    def inject_overcurrent(self) -> None:
        """Test hook: the next current reading exceeds the trip level (the driver must trip)."""
        self._state[k.S_INJECT_OC] = 1.0

    # --- running ----------------------------------------------------------------------
    def run_steps(self, n_steps: int, decimation: int = 1, average: bool = False) -> np.ndarray:
        """Run ``n_steps`` control cycles; return one row of ``kernel.O_*`` per ``decimation``
        cycles: the last of them, or with ``average`` their mean (a boxcar)."""
        out = np.empty((n_steps // decimation, k.N_OUT))
        rows = k.run(self._state, self._params, *self._cog, self._table, self._rng, n_steps, decimation, average, out)
        if rows:
            self._last = out[rows - 1 : rows]
        return out[:rows]

    def last_sample(self) -> np.ndarray:
        return self._last[0].copy()

    @property
    def true_angle_rad(self) -> float:
        return float(self._state[k.S_THETA])

    @property
    def true_velocity_rad_s(self) -> float:
        return float(self._state[k.S_OMEGA])

    @property
    def velocity_integrator(self) -> float:
        """The velocity loop's integrator [effort unit] now: what ODrive's anticogging
        calibration records (``vel_integrator_torque``); the benchmark's ODrive-style baseline reads it."""
        return float(self._state[k.S_VEL_INT])
