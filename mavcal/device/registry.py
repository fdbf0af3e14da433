"""Device URLs and the backend registry: ``open_device(url)`` picks a backend by scheme.

Backends register through the ``mavcal.devices`` entry-point group (as python-can does for
its interfaces), so a transport in another package plugs in without touching mavcal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import metadata
from urllib.parse import parse_qsl

from ..errors import InputError
from .base import Device

_registered: dict[str, type[Device]] = {}


@dataclass(frozen=True)
class DeviceURL:
    """``scheme://target?key=value&...``; the target may itself be a URL (``socket://...``)."""

    text: str
    scheme: str
    target: str
    params: dict[str, str] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> DeviceURL:
        scheme, sep, rest = text.partition("://")
        if not sep or not scheme:
            raise InputError(f"device URL {text!r}: expected SCHEME://TARGET, e.g. sim://gbm2804")
        target, _, query = rest.rpartition("?") if "?" in rest else (rest, "", "")
        try:
            pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
        except ValueError:
            raise InputError(f"device URL {text!r}: cannot read the query {query!r}") from None
        params = dict(pairs)
        if len(params) != len(pairs):
            raise InputError(f"device URL {text!r}: a query key is repeated")
        return cls(text=text, scheme=scheme.lower(), target=target, params=params)

    def check_params(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.params) - allowed)
        if unknown:
            raise InputError(f"device URL {self.text!r}: unknown option {unknown[0]!r} (known: {', '.join(sorted(allowed))})")

    def number(self, key: str, kind: type, default, minimum=None):
        """Typed query value, with a one-line error naming the key."""
        if key not in self.params:
            return default
        try:
            value = kind(self.params[key])
        except ValueError:
            noun = {int: "an integer", float: "a number"}.get(kind, f"a {kind.__name__}")
            raise InputError(f"device URL {self.text!r}: {key}={self.params[key]!r} is not {noun}") from None
        if minimum is not None and value < minimum:
            raise InputError(f"device URL {self.text!r}: {key} must be >= {minimum}")
        return value


def register_backend(scheme: str, cls: type[Device]) -> None:
    """Register a backend class for ``scheme`` (entry points do this for installed ones)."""
    _registered[scheme.lower()] = cls


def schemes() -> list[str]:
    """Every known URL scheme (nothing is imported to list them)."""
    return sorted(set(_registered) | {ep.name for ep in metadata.entry_points(group="mavcal.devices")})


def backend(scheme: str) -> type[Device] | None:
    """The backend class for ``scheme``; only that backend's module is imported."""
    if scheme in _registered:
        return _registered[scheme]
    for ep in metadata.entry_points(group="mavcal.devices", name=scheme):
        return ep.load()
    return None


def open_device(url: str) -> Device:
    """Construct (not yet open) the device a URL names; use it as a context manager."""
    parsed = DeviceURL.parse(url)
    cls = backend(parsed.scheme)
    if cls is None:
        raise InputError(f"device URL {url!r}: unknown scheme {parsed.scheme!r} (known: {', '.join(schemes())})")
    return cls.from_url(parsed)
