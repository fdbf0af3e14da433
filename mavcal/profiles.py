"""Motor profiles: what mavcal knows about a motor before it touches it.

A profile is a TOML file (``profiles/*.toml``, shipped inside the package) describing a real
motor and its driver: slots and poles, encoder resolution and limits are required; the torque
constant, inertia, winding, controller gains and bus voltage are optional and used where known
(Nm tables and reports, sweep corrections, sweep speeds). Collection grids, the cogging orders
it resolves and sweep speeds come from these alone (:mod:`mavcal.collect.settings`).

An optional ``[sim]`` section holds the physics only the simulator uses (cogging amplitudes,
friction, PWM, thermal model, unit-to-unit spread). Nothing outside :mod:`mavcal.sim` reads it:
a profile for a real motor has no ``[sim]`` and needs none.

Dimensional values carry their unit (``"0.045 Nm/A"``), converted to SI on load (attribute
names say the unit). Each field declares its TOML key, unit, bounds and description
(:mod:`mavcal.profile_fields`), so one loader validates every section, one writer dumps a
document that loads again, and ``profiles init`` writes its template from the same declarations.
The flat layout of earlier recordings is upgraded on load (:mod:`mavcal.profile_upgrade`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from . import profile_upgrade
from .errors import ProfileError
from .profile_fields import build, dump
from .profile_fields import plain as _n
from .profile_fields import quantity as _q

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# Bounds on the fields that size work and memory: the collection resolves the first three
# multiples of LCM(slots, poles) on a hold grid of >= 4x that order, and the simulator steps
# at the loop rate.
MAX_COGGING_FUNDAMENTAL = 4096
MAX_SIM_HARMONICS = 1000


# --- what a real motor has ---------------------------------------------------------------


@dataclass(frozen=True)
class Motor:
    slots: int = _n("slots", int, 3, maximum=1000, doc="stator slots (teeth)")
    poles: int = _n("poles", int, 2, maximum=1000, doc="magnet poles (twice the pole pairs)")
    kt_nm_per_a: float | None = _q("kt", "Nm/A", 0.0, exclusive=True, default=None,
                                   doc="torque constant; optional: Nm tables and reports, sweep inertia correction")
    inertia_kg_m2: float | None = _q("inertia", "kg m^2", 0.0, exclusive=True, default=None,
                                     doc="rotor + load inertia; optional: sweep speed and inertia correction")
    kt_tolerance: float = _q("kt_tolerance", "fraction", 0.0, default=0.05,
                             doc="unit-to-unit spread of a unit's torque constant about kt (1 sigma); the sweep's "
                                 "inertial correction is uncertain by it (the simulator draws its units with it)")
    inertia_tolerance: float = _q("inertia_tolerance", "fraction", 0.0, default=0.0,
                                  doc="uncertainty of inertia (1 sigma); state it when a load's inertia is estimated")
    phase_resistance_ohm: float | None = _q("phase_resistance", "ohm", 0.0, exclusive=True, default=None,
                                            doc="phase resistance; optional: duty-unit devices")
    phase_inductance_h: float | None = _q("phase_inductance", "H", 0.0, exclusive=True, default=None,
                                          doc="phase inductance; optional")
    viscous_nm_s_per_rad: float | None = _q("viscous", "Nm s/rad", 0.0, default=None,
                                            doc="viscous drag of the bearings; optional: removed from sweeps")
    magnet_temp_coeff_per_k: float = _q("magnet_temp_coeff", "1/K", default=-0.0012,
                                        doc="magnet strength change with temperature (NdFeB about -0.12 %/K)")

    @property
    def pole_pairs(self) -> int:
        return self.poles // 2

    @property
    def cogging_fundamental(self) -> int:
        """Mechanical order of the ideal motor's cogging: LCM(slots, poles)."""
        return math.lcm(self.slots, self.poles)

    @property
    def expected_max_order(self) -> int:
        """Highest cogging order a collection resolves: the ideal motor's third harmonic,
        3 x LCM(slots, poles) (slot, pole and low orders from imperfection lie below it)."""
        return 3 * self.cogging_fundamental


@dataclass(frozen=True)
class Encoder:
    cpr: int = _n("cpr", int, 4, maximum=1 << 24, doc="encoder counts per mechanical revolution")


@dataclass(frozen=True)
class Limits:
    current_a: float = _q("current", "A", 0.0, exclusive=True, doc="continuous current the run may use")
    temperature_c: float = _q("temperature", "degC", doc="winding temperature that aborts a run")
    position_error_rad: float = _q("position_error", "rad", 0.0, exclusive=True,
                                   doc="|setpoint - angle| that aborts a run")
    overcurrent_trip_a: float | None = _q("overcurrent_trip", "A", 0.0, exclusive=True, default=None,
                                          doc="the driver's own over-current trip; optional")


@dataclass(frozen=True)
class Controller:
    """Cascaded position P -> velocity PI -> current, as the device's firmware is configured."""

    loop_rate_hz: float | None = _q("loop_rate", "Hz", 100.0, default=None, maximum=100e3,
                                    doc="control loop rate; optional")
    pos_gain_per_s: float | None = _q("pos_gain", "1/s", 0.0, default=None, doc="position gain; optional")
    vel_gain_a_s_per_rad: float | None = _q("vel_gain", "A/(rad/s)", 0.0, default=None,
                                            doc="velocity gain; optional: sets the sweep speed (devices "
                                                "that report their gains override it)")
    vel_integrator_gain_a_per_rad: float | None = _q("vel_integrator_gain", "A/rad", 0.0, default=None,
                                                     doc="velocity integrator gain; optional")
    vel_estimator_bandwidth_hz: float | None = _q("vel_estimator_bandwidth", "Hz", 0.0, exclusive=True,
                                                  default=None, doc="velocity estimator bandwidth; optional")
    current_bandwidth_hz: float | None = _q("current_bandwidth", "Hz", 0.0, exclusive=True, default=None,
                                            doc="current loop bandwidth; optional")
    effort_unit: str = _n("effort_unit", str, default="A", doc="unit of the controller's output: A, Nm or duty")


@dataclass(frozen=True)
class Driver:
    bus_voltage_v: float | None = _q("bus_voltage", "V", 0.0, exclusive=True, default=None,
                                     doc="supply voltage; optional: duty-unit devices")


# --- what only the simulator uses ([sim] section) ---------------------------------------


@dataclass(frozen=True)
class SimEncoder:
    noise_counts: float = _q("noise", "counts", 0.0, default=0.0)
    eccentricity_rad: float = _q("eccentricity", "rad", 0.0, default=0.0)


@dataclass(frozen=True)
class SimDriver:
    pwm_frequency_hz: float = _q("pwm_frequency", "Hz", 0.0, exclusive=True)
    pwm_resolution_counts: int = _n("pwm_resolution", int, 2)
    deadtime_s: float = _q("deadtime", "s", 0.0, default=0.0)
    current_noise_a: float = _q("current_noise", "A", 0.0, default=0.0)
    torque_ripple_6x_fraction: float = _q("torque_ripple_6x", "fraction", 0.0, default=0.0)
    torque_ripple_12x_fraction: float = _q("torque_ripple_12x", "fraction", 0.0, default=0.0)


@dataclass(frozen=True)
class Thermal:
    ambient_c: float = _q("ambient", "degC", default=25.0)
    thermal_resistance_k_per_w: float = _q("thermal_resistance", "K/W", 0.0, exclusive=True, default=10.0)
    thermal_capacitance_j_per_k: float = _q("thermal_capacitance", "J/K", 0.0, exclusive=True, default=20.0)


@dataclass(frozen=True)
class Friction:
    stiction_nm: float = _q("stiction", "Nm", 0.0)
    coulomb_nm: float = _q("coulomb", "Nm", 0.0)
    stribeck_velocity_rad_s: float = _q("stribeck_velocity", "rad/s", 0.0, exclusive=True, default=0.05)


@dataclass(frozen=True)
class Harmonic:
    """One term ``amplitude * cos(order * angle + phase)`` of a torque in mechanical angle."""

    order: int = _n("order", int, 1, maximum=3 * MAX_COGGING_FUNDAMENTAL)
    amplitude_nm: float = _q("amplitude", "Nm", 0.0)
    phase_rad: float = _q("phase", "rad", default=0.0)


@dataclass(frozen=True)
class Load:
    """An arm on the shaft: torque ``moment * g * cos(angle + phase)`` opposing the motor."""

    gravity_moment_kg_m: float = _q("gravity_moment", "kg m", 0.0, default=0.0)
    gravity_phase_rad: float = _q("gravity_phase", "rad", default=0.0)


@dataclass(frozen=True)
class Spread:
    """Unit-to-unit variation (one standard deviation) drawn for each simulated unit."""

    cogging_amplitude_fraction: float = _q("cogging_amplitude", "fraction", 0.0, default=0.1)
    cogging_phase_rad: float = _q("cogging_phase", "rad", 0.0, default=0.1)
    friction_fraction: float = _q("friction", "fraction", 0.0, default=0.15)
    kt_fraction: float | None = _q("kt", "fraction", 0.0, default=None)  # None: the motor's kt_tolerance
    eccentricity_fraction: float = _q("eccentricity", "fraction", 0.0, default=0.3)


@dataclass(frozen=True)
class Broadband:
    """Small cogging content at every order 1..``max_order``, as measured motors carry (magnet-to-
    magnet spread, eccentricities, sidebands). Amplitudes fall as ``order**-decay`` with a random
    factor and phase per unit; together they are ``share`` of the RMS of all cogging (the listed
    harmonics plus this part)."""

    share: float = _q("share", "fraction", 0.0, default=0.0)
    decay: float = _n("decay", float, 0.0, default=1.0)
    max_order: int = _n("max_order", int, 1, default=300, maximum=3 * MAX_COGGING_FUNDAMENTAL)


@dataclass(frozen=True)
class SimPhysics:
    """The ``[sim]`` section: the simulated motor's physics beyond what the profile's real part says."""

    encoder: SimEncoder
    driver: SimDriver
    thermal: Thermal
    friction: Friction
    cogging: tuple[Harmonic, ...]
    load: Load
    spread: Spread
    broadband: Broadband = field(default_factory=Broadband)


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    motor: Motor
    encoder: Encoder
    limits: Limits
    controller: Controller
    driver: Driver
    sim: SimPhysics | None = None
    source: str = ""

    def require_sim(self) -> SimPhysics:
        """The ``[sim]`` section, or a one-line error saying the simulator cannot run this profile."""
        if self.sim is None:
            raise ProfileError(f"profile {self.name!r} describes a real motor (no [sim] section): "
                               "sim:// needs one (see the shipped profiles)")
        return self.sim

    def to_document(self) -> dict[str, Any]:
        """The profile as a TOML-shaped dict in SI units; :func:`from_document` reads it back."""
        doc: dict[str, Any] = {"profile": {"name": self.name, "description": self.description}}
        for name in REAL_SECTIONS:
            doc[name] = dump(getattr(self, name))
        if self.sim is not None:
            # broadband is not part of most profiles, and older readers do not know the section
            doc["sim"] = {name: dump(getattr(self.sim, name)) for name in _SIM_SECTIONS
                          if not (name == "broadband" and self.sim.broadband.share == 0)}
            doc["sim"]["cogging"] = [dump(h) for h in self.sim.cogging]
        return doc


REAL_SECTIONS: dict[str, type] = {"motor": Motor, "encoder": Encoder, "limits": Limits, "controller": Controller,
                              "driver": Driver}
_OPTIONAL_SECTIONS = {"controller", "driver"}
_SIM_SECTIONS: dict[str, type] = {"encoder": SimEncoder, "driver": SimDriver, "thermal": Thermal,
                                  "friction": Friction, "load": Load, "spread": Spread, "broadband": Broadband}
_SIM_OPTIONAL = {"encoder", "thermal", "load", "spread", "broadband"}
# Real-part fields the simulator's plant and firmware need (optional for a real motor).
_SIM_NEEDS = {"motor": ("kt", "inertia", "phase_resistance", "phase_inductance", "viscous"),
              "limits": ("overcurrent_trip",),
              "controller": ("loop_rate", "pos_gain", "vel_gain", "vel_integrator_gain", "vel_estimator_bandwidth",
                             "current_bandwidth"),
              "driver": ("bus_voltage",)}


def _known(where: str, doc: dict, known: set[str]) -> None:
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ProfileError(f"{where}{unknown[0]}: unknown section (known: {', '.join(sorted(known))})")


def _build_sim(doc: Any, real: dict[str, Any]) -> SimPhysics:
    if not isinstance(doc, dict):
        raise ProfileError("sim: expected a table")
    _known("sim.", doc, set(_SIM_SECTIONS) | {"cogging"})
    for section, keys in _SIM_NEEDS.items():
        for key in keys:
            f = next(f for f in dataclasses.fields(real[section]) if f.metadata["toml"] == key)
            if getattr(real[section], f.name) is None:
                raise ProfileError(f"{section}.{key}: missing (the simulator's [sim] section needs it)")
    parts = {}
    for name, cls in _SIM_SECTIONS.items():
        if name not in doc and name not in _SIM_OPTIONAL:
            raise ProfileError(f"sim.{name}: missing section")
        parts[name] = build(cls, doc.get(name, {}), f"sim.{name}")
    cogging_doc = doc.get("cogging", [])
    if not isinstance(cogging_doc, list) or not cogging_doc:
        raise ProfileError("sim.cogging: expected at least one [[sim.cogging]] harmonic")
    if len(cogging_doc) > MAX_SIM_HARMONICS:
        raise ProfileError(f"sim.cogging: at most {MAX_SIM_HARMONICS} harmonics, got {len(cogging_doc)}")
    cogging = tuple(build(Harmonic, h, f"sim.cogging[{i}]") for i, h in enumerate(cogging_doc))
    if parts["broadband"].share >= 1.0:
        raise ProfileError("sim.broadband.share: must be < 1 (a fraction of the whole cogging RMS)")
    return SimPhysics(cogging=cogging, **parts)


def from_document(doc: dict[str, Any], source: str = "") -> Profile:
    """Validate a parsed profile document (the flat layout of earlier mavcal is upgraded first);
    every error names the offending field."""
    if isinstance(doc, dict) and "sim" not in doc and profile_upgrade.is_flat(doc):
        doc = profile_upgrade.upgrade(doc)
    _known("", doc, set(REAL_SECTIONS) | {"profile", "sim"})
    head = doc.get("profile", {})
    if not isinstance(head, dict) or not isinstance(head.get("name"), str) or not head["name"]:
        raise ProfileError("profile.name: missing")
    extra = sorted(set(head) - {"name", "description"})
    if extra:
        raise ProfileError(f"profile.{extra[0]}: unknown key (known: description, name)")
    sections = {}
    for name, cls in REAL_SECTIONS.items():
        if name not in doc and name not in _OPTIONAL_SECTIONS:
            raise ProfileError(f"{name}: missing section")
        sections[name] = build(cls, doc.get(name, {}), name)
    motor, limits = sections["motor"], sections["limits"]
    if motor.poles % 2:
        raise ProfileError(f"motor.poles: must be even (pole pairs), got {motor.poles}")
    if motor.cogging_fundamental > MAX_COGGING_FUNDAMENTAL:
        raise ProfileError(f"motor: LCM(slots, poles) = {motor.cogging_fundamental} is above "
                           f"{MAX_COGGING_FUNDAMENTAL} (the collection grid would be >= 12x that)")
    if limits.overcurrent_trip_a is not None and limits.overcurrent_trip_a < limits.current_a:
        raise ProfileError("limits.overcurrent_trip: must be >= limits.current")
    if sections["controller"].effort_unit not in ("A", "Nm", "duty"):
        raise ProfileError("controller.effort_unit: must be one of A, Nm, duty")
    sim = _build_sim(doc["sim"], sections) if "sim" in doc else None
    return Profile(name=head["name"], description=str(head.get("description", "")), sim=sim, source=source,
                   **sections)


def _shipped_dir() -> Path:
    """Profiles inside the installed package, or ``profiles/`` of a source checkout."""
    installed = Path(str(resources.files("mavcal"))) / "profiles"
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parent.parent / "profiles"


def shipped_profiles() -> dict[str, Path]:
    """Name -> path of every profile shipped with mavcal."""
    return {p.stem: p for p in sorted(_shipped_dir().glob("*.toml"))}


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a shipped profile by name, or any profile file by path."""
    text = str(name_or_path)
    path = Path(text)
    shipped = shipped_profiles()
    if text in shipped:
        path = shipped[text]
    elif not (text.endswith(".toml") or path.exists()):
        close = difflib.get_close_matches(text, list(shipped), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ProfileError(f"no profile named {text!r} (shipped: {', '.join(shipped)}){hint}")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError(f"{path}: no such profile file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML ({exc})") from None
    try:
        return from_document(doc, source=str(path))
    except ProfileError as exc:
        raise ProfileError(f"{path.name}: {exc}") from None

