"""One simulated motor unit drawn from a profile's nominal values and unit-to-unit spread.

The truth here is what a calibration tries to recover. Tests and benchmarks read it;
calibration code never does (it only sees the Device interface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..profiles import Broadband, Profile

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class UnitTruth:
    """Ground truth of one unit. Torques in Nm, angles in mechanical rad (true rotor frame)."""

    profile: Profile
    unit: int
    serial_number: str
    kt_nm_per_a: float
    cogging_orders: np.ndarray  # int
    cogging_amplitudes_nm: np.ndarray
    cogging_phases_rad: np.ndarray
    stiction_nm: float
    coulomb_nm: float
    viscous_nm_s_per_rad: float
    eccentricity_rad: float
    eccentricity_phase_rad: float
    gravity_torque_nm: float
    gravity_phase_rad: float
    ripple_phases_rad: tuple[float, float]

    def cogging_nm(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """Torque [Nm] the motor must produce to hold the rotor at true angle theta (cogging only)."""
        theta = np.asarray(theta_rad, dtype=float)[..., None]
        terms = self.cogging_amplitudes_nm * np.cos(self.cogging_orders * theta + self.cogging_phases_rad)
        return terms.sum(axis=-1)

    def holding_torque_nm(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """All angle-dependent holding torque [Nm]: cogging plus gravity load (at 25 degC)."""
        theta = np.asarray(theta_rad, dtype=float)
        return self.cogging_nm(theta) + self.gravity_torque_nm * np.cos(theta + self.gravity_phase_rad)

    def encoder_angle(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """Noise-free encoder reading [rad] at true angle theta: eccentricity is an order-1 error."""
        theta = np.asarray(theta_rad, dtype=float)
        return theta + self.eccentricity_rad * np.sin(theta + self.eccentricity_phase_rad)

    def true_angle(self, encoder_rad: np.ndarray | float) -> np.ndarray:
        """Invert :meth:`encoder_angle` (a monotone map) by Newton iteration."""
        target = np.asarray(encoder_rad, dtype=float)
        theta = target.copy()
        for _ in range(8):
            residual = self.encoder_angle(theta) - target
            slope = 1.0 + self.eccentricity_rad * np.cos(theta + self.eccentricity_phase_rad)
            theta = theta - residual / slope
        return theta

    def torque_ripple_factor(self, theta_rad: np.ndarray | float) -> np.ndarray:
        """Torque per ampere relative to Kt at true angle theta: the driver's 6x and 12x
        electrical ripple, as the kernel applies it (torque = Kt * current * this factor)."""
        elec = self.profile.motor.pole_pairs * np.asarray(theta_rad, dtype=float)
        driver = self.profile.require_sim().driver
        return (1.0 + driver.torque_ripple_6x_fraction * np.cos(6.0 * elec + self.ripple_phases_rad[0])
                + driver.torque_ripple_12x_fraction * np.cos(12.0 * elec + self.ripple_phases_rad[1]))

    def holding_effort_in_encoder_frame(self, encoder_rad: np.ndarray | float) -> np.ndarray:
        """What a perfect calibration finds: the current [A] that holds the rotor, indexed by
        measured angle. The torque ripple modulates what each ampere gives, so the current
        carries its sidebands (orders LCM +- 6 x pole pairs): a table must hold them too."""
        theta = self.true_angle(encoder_rad)
        return self.holding_torque_nm(theta) / (self.kt_nm_per_a * self.torque_ripple_factor(theta))

    def cogging_effort_in_encoder_frame(self, encoder_rad: np.ndarray | float) -> np.ndarray:
        """The current [A] that holds the rotor against cogging alone, indexed by measured angle."""
        theta = self.true_angle(encoder_rad)
        return self.cogging_nm(theta) / (self.kt_nm_per_a * self.torque_ripple_factor(theta))


def _with_broadband(bb: Broadband, orders, amps, phases, rng):
    """Add the profile's [sim.broadband] content (every order up to ``max_order``, amplitude falling
    as ``order**-decay`` times a Rayleigh factor, uniform phase) scaled to its share of the RMS
    of all cogging. Drawn after everything else, so profiles without it keep their units."""
    if bb.share <= 0.0:
        return orders, amps, phases
    extra = np.arange(1, bb.max_order + 1, dtype=np.int64)
    shape = extra.astype(float) ** -bb.decay * rng.rayleigh(1.0, extra.size)
    extra_phases = rng.uniform(-math.pi, math.pi, extra.size)
    listed_power = float(np.sum(amps**2)) / 2.0
    # share^2 = P_bb / (P_listed + P_bb)  =>  P_bb = listed * share^2 / (1 - share^2)
    target = listed_power * bb.share**2 / (1.0 - bb.share**2)
    shape *= math.sqrt(target / (float(np.sum(shape**2)) / 2.0))
    return (np.concatenate([orders, extra]), np.concatenate([amps, shape]), np.concatenate([phases, extra_phases]))


def draw_unit(profile: Profile, unit: int = 0) -> UnitTruth:
    """Draw unit number ``unit`` of ``profile``: the same unit number always gives the same motor."""
    if unit < 0:
        raise ValueError("unit must be >= 0")
    seed = [unit, *profile.name.encode()]
    rng = np.random.default_rng(seed)
    sim = profile.require_sim()
    spread = sim.spread
    orders = np.array([h.order for h in sim.cogging], dtype=np.int64)
    amps = np.array([h.amplitude_nm for h in sim.cogging])
    phases = np.array([h.phase_rad for h in sim.cogging])
    amps = amps * np.clip(1.0 + spread.cogging_amplitude_fraction * rng.standard_normal(len(amps)), 0.2, None)
    phases = phases + spread.cogging_phase_rad * rng.standard_normal(len(phases))
    friction_scale = max(0.2, 1.0 + spread.friction_fraction * rng.standard_normal())
    ecc = sim.encoder.eccentricity_rad * max(0.0, 1.0 + spread.eccentricity_fraction * rng.standard_normal())
    ecc_phase = rng.uniform(-math.pi, math.pi)
    kt_spread = profile.motor.kt_tolerance if spread.kt_fraction is None else spread.kt_fraction
    kt = profile.motor.kt_nm_per_a * (1.0 + kt_spread * rng.standard_normal())
    ripple_phases = (float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-math.pi, math.pi)))
    orders, amps, phases = _with_broadband(sim.broadband, orders, amps, phases, rng)
    f = sim.friction
    return UnitTruth(
        profile=profile,
        unit=unit,
        serial_number=f"SIM-{profile.name.upper()}-{unit:05d}",
        kt_nm_per_a=kt,
        cogging_orders=orders,
        cogging_amplitudes_nm=amps,
        cogging_phases_rad=phases,
        stiction_nm=max(f.stiction_nm, f.coulomb_nm) * friction_scale,
        coulomb_nm=f.coulomb_nm * friction_scale,
        viscous_nm_s_per_rad=profile.motor.viscous_nm_s_per_rad * friction_scale,
        eccentricity_rad=ecc,
        eccentricity_phase_rad=ecc_phase,
        gravity_torque_nm=sim.load.gravity_moment_kg_m * GRAVITY_M_S2,
        gravity_phase_rad=sim.load.gravity_phase_rad,
        ripple_phases_rad=ripple_phases,
    )
