"""Motor + driver profiles: what mavcal knows about a motor before it touches it.

A profile is a TOML file (``profiles/*.toml``, shipped inside the package) with one
table per section. Every dimensional value is written with its unit (``"0.045 Nm/A"``)
and converted to SI on load; attribute names carry the SI unit. Each dataclass field
declares its TOML key and unit in its metadata, so one loader validates every section
and one writer turns a profile back into a document that loads again.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ProfileError
from .units import parse_quantity

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _q(key: str, unit: str, minimum: float | None = None, exclusive: bool = False, default: Any = dataclasses.MISSING):
    """A dimensional field written in TOML as ``"<number> <unit>"``."""
    meta = {"toml": key, "unit": unit, "min": minimum, "exclusive": exclusive}
    return field(default=default, metadata=meta)


def _n(key: str, kind: type, minimum: float | None = None, default: Any = dataclasses.MISSING):
    """A plain number or string field (counts, orders, names)."""
    return field(default=default, metadata={"toml": key, "kind": kind, "min": minimum})


@dataclass(frozen=True)
class Motor:
    slots: int = _n("slots", int, 3)
    poles: int = _n("poles", int, 2)
    kt_nm_per_a: float = _q("kt", "Nm/A", 0.0, exclusive=True)
    inertia_kg_m2: float = _q("inertia", "kg m^2", 0.0, exclusive=True)
    phase_resistance_ohm: float = _q("phase_resistance", "ohm", 0.0, exclusive=True)
    phase_inductance_h: float = _q("phase_inductance", "H", 0.0, exclusive=True)
    magnet_temp_coeff_per_k: float = _q("magnet_temp_coeff", "1/K", default=-0.0012)

    @property
    def pole_pairs(self) -> int:
        return self.poles // 2

    @property
    def cogging_fundamental(self) -> int:
        """Mechanical order of the ideal motor's cogging: LCM(slots, poles)."""
        return math.lcm(self.slots, self.poles)


@dataclass(frozen=True)
class Encoder:
    cpr: int = _n("cpr", int, 4)
    noise_counts: float = _q("noise", "counts", 0.0, default=0.0)
    eccentricity_rad: float = _q("eccentricity", "rad", 0.0, default=0.0)


@dataclass(frozen=True)
class Limits:
    current_a: float = _q("current", "A", 0.0, exclusive=True)
    overcurrent_trip_a: float = _q("overcurrent_trip", "A", 0.0, exclusive=True)
    temperature_c: float = _q("temperature", "degC")
    position_error_rad: float = _q("position_error", "rad", 0.0, exclusive=True)


@dataclass(frozen=True)
class Controller:
    """Cascaded position P -> velocity PI -> current, run at ``loop_rate_hz``."""

    loop_rate_hz: float = _q("loop_rate", "Hz", 100.0)
    pos_gain_per_s: float = _q("pos_gain", "1/s", 0.0)
    vel_gain_a_s_per_rad: float = _q("vel_gain", "A/(rad/s)", 0.0)
    vel_integrator_gain_a_per_rad: float = _q("vel_integrator_gain", "A/rad", 0.0)
    vel_estimator_bandwidth_hz: float = _q("vel_estimator_bandwidth", "Hz", 0.0, exclusive=True)
    current_bandwidth_hz: float = _q("current_bandwidth", "Hz", 0.0, exclusive=True)
    effort_unit: str = _n("effort_unit", str, default="A")


@dataclass(frozen=True)
class Driver:
    bus_voltage_v: float = _q("bus_voltage", "V", 0.0, exclusive=True)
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
    viscous_nm_s_per_rad: float = _q("viscous", "Nm s/rad", 0.0)
    stribeck_velocity_rad_s: float = _q("stribeck_velocity", "rad/s", 0.0, exclusive=True, default=0.05)


@dataclass(frozen=True)
class Harmonic:
    """One term ``amplitude * cos(order * angle + phase)`` of a torque in mechanical angle."""

    order: int = _n("order", int, 1)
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
    kt_fraction: float = _q("kt", "fraction", 0.0, default=0.03)
    eccentricity_fraction: float = _q("eccentricity", "fraction", 0.0, default=0.3)


@dataclass(frozen=True)
class Broadband:
    """Simulator only: small cogging content at every order 1..``max_order``, as measured motors
    carry (magnet-to-magnet spread, eccentricities, sidebands). Amplitudes fall as
    ``order**-decay`` with a random factor and phase per unit; together they are ``share`` of
    the RMS of all cogging (the listed harmonics plus this part)."""

    share: float = _q("share", "fraction", 0.0, default=0.0)
    decay: float = _n("decay", float, 0.0, default=1.0)
    max_order: int = _n("max_order", int, 1, default=300)


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    motor: Motor
    encoder: Encoder
    limits: Limits
    controller: Controller
    driver: Driver
    thermal: Thermal
    friction: Friction
    cogging: tuple[Harmonic, ...]
    load: Load
    spread: Spread
    broadband: Broadband = field(default_factory=Broadband)
    source: str = ""

    def to_document(self) -> dict[str, Any]:
        """The profile as a TOML-shaped dict in SI units; :func:`from_document` reads it back."""
        doc: dict[str, Any] = {"profile": {"name": self.name, "description": self.description}}
        for name, section in _SECTIONS.items():
            if name == "broadband" and self.broadband.share == 0:
                continue  # not part of most profiles; older readers do not know the section
            doc[name] = _dump(getattr(self, name))
        doc["cogging"] = [_dump(h) for h in self.cogging]
        return doc


_SECTIONS: dict[str, type] = {
    "motor": Motor,
    "encoder": Encoder,
    "limits": Limits,
    "controller": Controller,
    "driver": Driver,
    "thermal": Thermal,
    "friction": Friction,
    "load": Load,
    "spread": Spread,
    "broadband": Broadband,
}
_OPTIONAL_SECTIONS = {"thermal", "load", "spread", "broadband"}


def _dump(obj: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        out[f.metadata["toml"]] = f"{value!r} {f.metadata['unit']}" if "unit" in f.metadata else value
    return out


def _build(cls: type, table: Any, where: str) -> Any:
    """Validate one TOML table against ``cls``'s field metadata and construct it."""
    if not isinstance(table, dict):
        raise ProfileError(f"{where}: expected a table")
    by_key = {f.metadata["toml"]: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(by_key))
    if unknown:
        raise ProfileError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(by_key))})")
    values = {}
    for key, f in by_key.items():
        name = f"{where}.{key}"
        if key not in table:
            if f.default is dataclasses.MISSING:
                raise ProfileError(f"{name}: missing")
            continue
        raw = table[key]
        if "unit" in f.metadata:
            try:
                value = parse_quantity(raw, f.metadata["unit"])
            except ValueError as exc:
                raise ProfileError(f"{name}: {exc}") from None
        else:
            kind = f.metadata["kind"]
            if kind is int and (isinstance(raw, bool) or not isinstance(raw, int)):
                raise ProfileError(f"{name}: expected a whole number, got {raw!r}")
            if kind is str and not isinstance(raw, str):
                raise ProfileError(f"{name}: expected a string, got {raw!r}")
            if kind is float and not kind_is_number(raw):
                raise ProfileError(f"{name}: expected a number, got {raw!r}")
            value = raw
        minimum = f.metadata.get("min")
        if minimum is not None and kind_is_number(value):
            if value < minimum or (f.metadata.get("exclusive") and value == minimum):
                relation = ">" if f.metadata.get("exclusive") else ">="
                raise ProfileError(f"{name}: must be {relation} {minimum:g}, got {raw!r}")
        values[f.name] = value
    return cls(**values)


def kind_is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def from_document(doc: dict[str, Any], source: str = "") -> Profile:
    """Validate a parsed profile document; every error names the offending field."""
    known = set(_SECTIONS) | {"profile", "cogging"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ProfileError(f"{unknown[0]}: unknown section (known: {', '.join(sorted(known))})")
    head = doc.get("profile", {})
    if not isinstance(head, dict) or not isinstance(head.get("name"), str) or not head["name"]:
        raise ProfileError("profile.name: missing")
    extra = sorted(set(head) - {"name", "description"})
    if extra:
        raise ProfileError(f"profile.{extra[0]}: unknown key (known: description, name)")
    sections = {}
    for name, cls in _SECTIONS.items():
        if name not in doc and name not in _OPTIONAL_SECTIONS:
            raise ProfileError(f"{name}: missing section")
        sections[name] = _build(cls, doc.get(name, {}), name)
    cogging_doc = doc.get("cogging", [])
    if not isinstance(cogging_doc, list) or not cogging_doc:
        raise ProfileError("cogging: expected at least one [[cogging]] harmonic")
    cogging = tuple(_build(Harmonic, h, f"cogging[{i}]") for i, h in enumerate(cogging_doc))
    motor = sections["motor"]
    if motor.poles % 2:
        raise ProfileError(f"motor.poles: must be even (pole pairs), got {motor.poles}")
    if sections["limits"].overcurrent_trip_a < sections["limits"].current_a:
        raise ProfileError("limits.overcurrent_trip: must be >= limits.current")
    if sections["broadband"].share >= 1.0:
        raise ProfileError("broadband.share: must be < 1 (a fraction of the whole cogging RMS)")
    if sections["controller"].effort_unit not in ("A", "Nm", "duty"):
        raise ProfileError("controller.effort_unit: must be one of A, Nm, duty")
    return Profile(
        name=head["name"],
        description=str(head.get("description", "")),
        cogging=cogging,
        source=source,
        **sections,
    )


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
        raise ProfileError(f"no profile named {text!r} (shipped: {', '.join(shipped)})")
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
