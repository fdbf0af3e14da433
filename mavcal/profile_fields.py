"""Declared profile fields: each dataclass field of a profile section says its TOML key, unit,
bounds and a description, and these functions validate a TOML table against them (``build``)
and write one back (``dump``), so every section is read and written by the same code."""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Any

from .errors import ProfileError
from .units import parse_quantity


def quantity(key: str, unit: str, minimum: float | None = None, exclusive: bool = False,
             default: Any = dataclasses.MISSING, maximum: float | None = None, doc: str = ""):
    """A dimensional field written in TOML as ``"<number> <unit>"``."""
    meta = {"toml": key, "unit": unit, "min": minimum, "exclusive": exclusive, "max": maximum, "doc": doc}
    return field(default=default, metadata=meta)


def plain(key: str, kind: type, minimum: float | None = None, default: Any = dataclasses.MISSING,
          maximum: float | None = None, doc: str = ""):
    """A plain number or string field (counts, orders, names)."""
    return field(default=default, metadata={"toml": key, "kind": kind, "min": minimum, "max": maximum, "doc": doc})


def dump(obj: Any) -> dict[str, Any]:
    """A section as its TOML table in SI units (unset optional fields left out)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        out[f.metadata["toml"]] = f"{value!r} {f.metadata['unit']}" if "unit" in f.metadata else value
    return out


def check_bounds(f: dataclasses.Field, name: str, value: Any, raw: Any) -> None:
    """The field's declared minimum / maximum (the bounds keep absurd values from sizing work)."""
    minimum, maximum = f.metadata.get("min"), f.metadata.get("max")
    if not kind_is_number(value):
        return
    if minimum is not None and (value < minimum or (f.metadata.get("exclusive") and value == minimum)):
        relation = ">" if f.metadata.get("exclusive") else ">="
        raise ProfileError(f"{name}: must be {relation} {minimum:g}, got {raw!r}")
    if maximum is not None and value > maximum:
        raise ProfileError(f"{name}: must be <= {maximum:g}, got {raw!r}")


def build(cls: type, table: Any, where: str) -> Any:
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
        check_bounds(f, name, value, raw)
        values[f.name] = value
    return cls(**values)


def kind_is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
