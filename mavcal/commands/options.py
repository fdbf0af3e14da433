"""Options shared by the commands, declared once so every command spells them the same way.

``--device URL``, ``--profile NAME|PATH``, ``-o/--output``, ``-q/--quiet``, ``--json``,
``--force``, ``--strict`` and the collection options (method, convergence, safety limits)
that ``collect`` and ``calibrate`` both take. Every help line gives the unit and the default.
"""

from __future__ import annotations

from typing import Any

import click

from ..device import DeviceURL
from ..errors import InputError
from ..profiles import MAX_COGGING_FUNDAMENTAL, Profile, load_profile


def device_option(required: bool = True):
    return click.option("--device", "device_url", required=required, metavar="URL",
                        help="Device URL: sim://PROFILE?unit=N&seed=N, serial://PORT, can://IFACE/CHANNEL?node=N, "
                             "odrive-can://CHANNEL?node=N.")


def profile_option(help_text: str = "Motor profile, shipped name or file [default for sim://PROFILE: PROFILE; "
                                    "required for a real device]."):
    return click.option("--profile", "profile", default=None, metavar="NAME|PATH", help=help_text)


quiet_option = click.option("-q", "--quiet", is_flag=True, help="No progress or summary output (errors and "
                            "warnings still go to stderr).")
json_option = click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
strict_option = click.option("--strict", is_flag=True, help="turn mismatch warnings into errors (exit 2)")

# Collection flags by method (the rest apply to both): name -> flag, for "not an option of" errors.
HOLD_FLAGS = {"points": "--points", "passes": "--passes", "approach_speed": "--approach-speed",
              "creep_speed": "--creep-speed", "creep": "--creep", "settle_velocity": "--settle-velocity",
              "settle_position": "--settle-position", "dwell": "--dwell", "timeout": "--timeout",
              "average": "--average"}
SWEEP_FLAGS = {"speed": "--speed", "revolutions": "--revolutions", "runup": "--runup", "probe_speed": "--probe-speed"}
COMMON_FLAGS = {"method": "--method", "directions": "--directions", "until_converged": "--until-converged",
                "tolerance": "--tolerance", "max_order": "--max-order", "move_speed": "--move-speed",
                "sample_rate": "--sample-rate", "effort_limit": "--effort-limit",
                "position_error_limit": "--position-error-limit", "temperature_limit": "--temperature-limit"}
# option name -> HoldSettings / SweepSettings field
_FIELDS = {"points": "points", "passes": "passes", "approach_speed": "approach_speed_rad_s",
           "creep_speed": "creep_speed_rad_s", "creep": "creep_s", "settle_velocity": "settle_velocity_rad_s",
           "settle_position": "settle_position_rad", "dwell": "dwell_s", "timeout": "timeout_s",
           "average": "average_s", "speed": "speed_rad_s", "revolutions": "revolutions", "runup": "runup_s",
           "probe_speed": "probe_speed_rad_s",
           "directions": "directions", "tolerance": "tolerance", "max_order": "max_order",
           "move_speed": "move_speed_rad_s", "sample_rate": "sample_rate_hz"}
# Bounds on the flags that size a collection (a typo must not start a week-long run).
MAX_POINTS = 65536  # hold grid: as fine as the finest table
MAX_REVOLUTIONS = 100
POSITIVE = click.FloatRange(min=0.0, min_open=True)  # a quantity that must be > 0


def collection_options(method_default: str, converge_default: bool, sweep_speed_default: str):
    """The method, convergence and safety-limit options of ``collect`` (and ``calibrate``)."""
    options = [
        click.option("--method", type=click.Choice(["hold", "sweep"]), default=method_default, show_default=True,
                     help="hold: position holds on a grid (Piccoli & Yim); sweep: constant-velocity passes."),
        click.option("--until-converged/--no-until-converged", default=converge_default, show_default=True,
                     help="Stop once the harmonic estimate's in-pass standard error is within 0.75 % (sweeps: "
                          "often after one pass) or it changes less than --tolerance between passes (up to 4 "
                          "passes); --no-until-converged: exactly --passes / --revolutions."),
        click.option("--directions", type=click.Choice(["both", "fwd", "bwd"]), default="both", show_default=True,
                     help="Directions to measure (both cancels friction)."),
        click.option("--points", type=click.IntRange(2, MAX_POINTS), default=None,
                     help="Hold: grid size N [default: >= 4x 3*LCM(slots, poles), a power of 2]."),
        click.option("--passes", type=click.IntRange(min=1), default=None,
                     help="Hold: visit the grid in this many interleaved passes [default: 1; 4 with --until-converged]."),
        click.option("--speed", type=POSITIVE, default=None, help=f"Sweep: speed [rad/s; default: {sweep_speed_default}]."),
        click.option("--revolutions", type=click.IntRange(1, MAX_REVOLUTIONS), default=None,
                     help="Sweep: passes of one revolution each way [default: 1; at most 4 with --until-converged]."),
        click.option("--runup", type=POSITIVE, default=None,
                     help="Sweep: time at speed before and after each revolution [s; default: 0.3]."),
        click.option("--probe-speed", type=click.FloatRange(min=0.0), default=None,
                     help="Sweep: then one revolution forward at this speed, at least 1.5x --speed, which tells "
                          "ripple that grows with speed from cogging (the driver's dead time at 6 and 12x the pole "
                          "pairs) [rad/s; 0: none; default: 2x --speed when the motor has such orders to test]."),
        click.option("--tolerance", type=POSITIVE, default=None,
                     help="Relative change between passes that counts as converged [fraction; default: 0.02]."),
        click.option("--max-order", type=click.IntRange(1, 3 * MAX_COGGING_FUNDAMENTAL), default=None,
                     help="Highest cogging order to resolve [default: 3*LCM(slots, poles)]."),
        click.option("--approach-speed", type=POSITIVE, default=None,
                     help="Hold: ramp speed onto each point [rad/s; default: 0.5]."),
        click.option("--creep-speed", type=POSITIVE, default=None,
                     help="Hold: speed of the final creep onto each point [rad/s; default: 0.03]."),
        click.option("--creep", type=POSITIVE, default=None,
                     help="Hold: duration of the final creep onto each point, plus the grid steps beyond the first "
                          "(interleaved passes) [s; default: 0.15]."),
        click.option("--settle-velocity", type=POSITIVE, default=None,
                     help="Hold: settled below this |mean velocity| [rad/s; default: 0.1 at 16384 cpr, "
                          "x sqrt(16384/cpr)]."),
        click.option("--settle-position", type=POSITIVE, default=None,
                     help="Hold: settled below this |mean position error| [rad; default: 4 encoder counts]."),
        click.option("--dwell", type=POSITIVE, default=None,
                     help="Hold: how long the settle thresholds must hold [s; default: 0.01]."),
        click.option("--timeout", type=POSITIVE, default=None,
                     help="Hold: time per attempt to settle, retried once, then marked bad [s; default: 0.5]."),
        click.option("--average", type=POSITIVE, default=None,
                     help="Hold: averaging window once settled [s; default: 0.03]."),
        click.option("--move-speed", type=POSITIVE, default=None,
                     help="Speed of moves between measurements [rad/s; default: 1.0]."),
        click.option("--sample-rate", type=POSITIVE, default=None,
                     help="Recorded sample rate [Hz; default: hold 1000, sweep every control cycle, at most what the "
                          "link carries]."),
        click.option("--effort-limit", type=POSITIVE, default=None,
                     help="Abort above this |effort| for 0.1 s [device effort unit, A/Nm/duty; default: the "
                          "profile's limits.current]."),
        click.option("--position-error-limit", type=POSITIVE, default=None,
                     help="Abort above this |setpoint - angle| [rad; default: the profile's limits.position_error]."),
        click.option("--temperature-limit", type=float, default=None,
                     help="Abort above this winding temperature [degC; default: the profile's limits.temperature]."),
    ]

    def decorate(func):
        for option in reversed(options):
            func = option(func)
        return func

    return decorate


def given_options(ctx: click.Context) -> set[str]:
    """The collection options given on the command line (not defaults)."""
    from click.core import ParameterSource

    return {name for name in [*HOLD_FLAGS, *SWEEP_FLAGS, *COMMON_FLAGS]
            if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}


def collection_overrides(profile: Profile, options: dict[str, Any], given: set[str]) -> dict[str, Any]:
    """Settings keyword arguments (``HoldSettings/SweepSettings.for_profile``) from the options
    given; a flag of the other method is an error."""
    from ..collect import SafetyLimits

    method = options["method"]
    foreign = HOLD_FLAGS if method == "sweep" else SWEEP_FLAGS
    stray = sorted(foreign[n] for n in given if n in foreign)
    if stray:
        raise InputError(f"{', '.join(stray)}: not an option of --method {method}")
    overrides = {field: options[name] for name, field in _FIELDS.items() if name in given}
    if overrides.get("probe_speed_rad_s") == 0:
        overrides["probe_speed_rad_s"] = None  # no speed probe (the default is one where the motor needs it)
    if given & {"effort_limit", "position_error_limit", "temperature_limit"}:  # else the profile's, per unit
        overrides["limits"] = SafetyLimits.for_profile(profile, effort=options["effort_limit"],
                                                       position_error_rad=options["position_error_limit"],
                                                       temperature_c=options["temperature_limit"])
    return overrides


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
