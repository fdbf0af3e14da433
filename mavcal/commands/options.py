"""Options and lookups shared by the commands that drive a device."""

from __future__ import annotations

from ..device import DeviceURL
from ..errors import InputError
from ..profiles import Profile, load_profile


def profile_for_device(url: str, profile: str | None) -> Profile:
    """The ``--profile`` given, or for ``sim://PROFILE`` the simulated motor's own profile."""
    if profile:
        return load_profile(profile)
    parsed = DeviceURL.parse(url)
    if parsed.scheme == "sim" and parsed.target:
        return load_profile(parsed.target)
    raise InputError(f"--profile is required for device {url!r} (which motor is it?)")
