"""Options and lookups shared by the commands that drive a device."""

from __future__ import annotations

import click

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


def db_option(command):
    """``--db [URL]``: record the run in the results database (``--db`` alone: the default
    file, see docs/fleet.md; ``$MAVCAL_DB`` when the flag is absent)."""
    return click.option("--db", "db", is_flag=False, flag_value="", default=None, envvar="MAVCAL_DB",
                        metavar="[URL]", help="Record the run in this results database (sqlite:///PATH, a file path, "
                        "or postgresql://USER@HOST/DB; alone: the default SQLite file).")(command)


def tag_option(command):
    """``--tag key=value`` (repeatable): operator tags recorded with the run."""
    return click.option("--tag", "tags", multiple=True, metavar="KEY=VALUE",
                        help="Tag recorded with the run, e.g. price=12.50 or batch=A7 (repeat).")(command)


def store_url(db: str | None) -> str | None:
    """The database ``--db`` names: None (do not record), or a URL/path ("" is the default)."""
    if db is None:
        return None
    from ..store import default_url  # SQLAlchemy loads only for commands that record

    return db or default_url()
