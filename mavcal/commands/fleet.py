"""``mavcal fleet list|show|report|export``: the results database, read back."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

import click

from ..errors import ExitCode, InputError, MavcalError


class ExportUnsupported(MavcalError):
    """An export format whose library is not installed."""

    exit_code = ExitCode.UNSUPPORTED


def _db(command):
    from ..store.database import DB_ENV

    return click.option("--db", metavar="URL", default=None,
                        help=f"Results database (sqlite:///PATH, a file path, postgresql://USER@HOST/DB); "
                             f"default ${DB_ENV}, else the default SQLite file (docs/fleet.md).")(command)


def _when(value: str | None, option: str) -> datetime | None:
    if value is None:
        return None
    try:
        moment = datetime.fromisoformat(value)
    except ValueError:
        raise InputError(f"{option} {value!r}: expected an ISO date or time, e.g. 2026-12-15 or 2026-12-15T08:00") from None
    return moment if moment.tzinfo else moment.replace(tzinfo=timezone.utc)


def _filters(command):
    for option in reversed([
        click.option("--serial", help="Only this unit."),
        click.option("--profile", metavar="NAME", help="Only this motor profile."),
        click.option("--kind", type=click.Choice(["calibrate", "verify"]), help="Only this kind of run."),
        click.option("--tag", "tags", multiple=True, metavar="KEY=VALUE", help="Only runs with this tag (repeat: all)."),
        click.option("--since", help="Only runs started at or after this time (ISO; UTC unless it says)."),
        click.option("--until", help="Only runs started before this time (ISO; UTC unless it says)."),
    ]):
        command = option(command)
    return _db(command)


def _runs(db, serial=None, profile=None, kind=None, tags=(), since=None, until=None):
    from ..store import Store, default_url, parse_tags

    with Store(db or default_url()) as store:
        return store.runs(serial=serial, profile=profile, kind=kind, tags=parse_tags(tags),
                          since=_when(since, "--since"), until=_when(until, "--until"))


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.3g}%"


def _table(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    return ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]


def _run_lines(runs) -> list[str]:
    rows = [("started (UTC)", "kind", "serial", "profile", "result", "reduction", "TRR before", "TRR after", "tags")]
    for r in runs:
        rows.append((r.started_at.astimezone(timezone.utc).strftime("%Y-%m-%d %H:%M:%S"), r.kind, r.serial,
                     r.profile or "-", r.outcome if r.outcome != "error" else f"error {r.exit_code}",
                     "-" if r.reduction_rms_percent is None else f"{r.reduction_rms_percent:.1f}%",
                     _pct(r.trr_before), _pct(r.trr_after), " ".join(f"{k}={v}" for k, v in sorted(r.tags.items()))))
    return _table(rows)


@click.group(name="fleet")
def command() -> None:
    """Read the results database that calibrate --db and verify --db write."""


@command.command(name="list")
@_filters
@click.option("--json", "as_json", is_flag=True, help="Print the runs as JSON.")
def list_runs(db, serial, profile, kind, tags, since, until, as_json) -> None:
    """List recorded runs, oldest first.

    \b
    Example:
      mavcal fleet list --db results.sqlite --kind calibrate --since 2026-12-01
    """
    runs = _runs(db, serial, profile, kind, tags, since, until)
    if as_json:
        click.echo(json.dumps([r.as_dict() for r in runs], indent=2))
    elif runs:
        click.echo("\n".join(_run_lines(runs)))
    else:
        click.echo("no runs recorded match")


@command.command(name="show")
@click.argument("serial")
@_db
@click.option("--json", "as_json", is_flag=True, help="Print the unit's runs as JSON.")
def show(serial, db, as_json) -> None:
    """The history of one unit: every run recorded for SERIAL.

    \b
    Example:
      mavcal fleet show SIM-GBM2804-00001 --db results.sqlite
    """
    runs = _runs(db, serial=serial)
    if not runs:
        raise InputError(f"no runs recorded for serial {serial!r}")
    if as_json:
        click.echo(json.dumps([r.as_dict() for r in runs], indent=2))
        return
    click.echo("\n".join(_run_lines(runs)))
    for r in runs:
        detail = f"{r.started_at:%Y-%m-%d %H:%M:%S} {r.kind}: mavcal {r.mavcal_version} on {r.station or '?'}"
        if r.table_crc32:
            detail += f", table {r.table_size} x {r.table_dtype} CRC-32 {r.table_crc32}"
        if r.device_time_s is not None:
            detail += f", device time {r.device_time_s:.1f} s"
        click.echo(detail + (f", {r.outdir}" if r.outdir else ""))
        if r.error:
            click.echo(f"  error: {r.error}")


@command.command(name="report")
@_filters
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Write the HTML report here.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write fleet.json here ('-': stdout).")
@click.option("--x", "x_tag", metavar="TAG", help="Plot TRR against this numeric tag (Fig 5.8), e.g. price.")
def report(db, serial, profile, kind, tags, since, until, output, json_path, x_tag) -> None:
    """Compare units: Table 5.1, TRR after vs before (Fig 5.13), TRR vs a tag (Fig 5.8), yield.

    \b
    Example:
      mavcal fleet report --db results.sqlite -o fleet.html --x price
    """
    from ..fileio import atomic_write
    from ..report.fleet import fleet_document, render_fleet_report, table_rows

    if not (output or json_path):
        raise InputError("fleet report needs -o REPORT.html and/or --json FLEET.json")
    runs = _runs(db, serial, profile, kind, tags, since, until)
    doc = fleet_document(runs, x_tag)
    if not doc["units"]:
        raise InputError("no calibrate runs recorded match: nothing to report")
    if json_path == "-":
        click.echo(json.dumps(doc, indent=2))
    elif json_path:
        atomic_write(json_path, json.dumps(doc, indent=2) + "\n")
    if output:
        written = render_fleet_report(doc, output)
        if json_path != "-":
            from ..report.fleet import TABLE_HEAD

            click.echo("\n".join(_table([TABLE_HEAD, *table_rows(doc)])))
            fit, y = doc["fit"], doc["yield"]
            if fit:
                r2 = "n/a" if fit["r2"] is None else f"{fit['r2']:.4f}"
                click.echo(f"TRR after = {fit['slope']:.4f} x TRR before, R² {r2} ({fit['points']} units)")
            click.echo(f"yield {y['passed']}/{y['units']}; outliers: {', '.join(doc['outliers']) or 'none'}")
            click.echo("wrote " + " ".join(str(p) for p in written))


@command.command(name="export")
@_filters
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Output file.")
@click.option("--format", "fmt", type=click.Choice(["csv", "parquet"]),
              help="File format (default: from the file name, else csv).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def export(db, serial, profile, kind, tags, since, until, output, fmt, as_json) -> None:
    """Every matching run as one table row (tags as tag_<key> columns), for pandas and friends.

    \b
    Example:
      mavcal fleet export --db results.sqlite -o runs.csv
    """
    import pandas as pd

    from ..fileio import atomic_write

    fmt = fmt or ("parquet" if Path(output).suffix.lower() == ".parquet" else "csv")
    runs = _runs(db, serial, profile, kind, tags, since, until)
    rows = [{k: v for k, v in r.as_dict().items() if k != "tags"} | {f"tag_{k}": v for k, v in r.tags.items()}
            for r in runs]
    frame = pd.DataFrame(rows)
    if fmt == "csv":
        atomic_write(output, frame.to_csv(index=False))
    else:
        try:
            import pyarrow  # noqa: F401
        except ModuleNotFoundError:
            raise ExportUnsupported("--format parquet needs pyarrow (pip install 'mavcal[parquet]')") from None
        import io

        buffer = io.BytesIO()
        frame.to_parquet(buffer, index=False)
        atomic_write(output, buffer.getvalue())
    if as_json:
        click.echo(json.dumps({"runs": len(frame), "output": str(output), "format": fmt}))
    else:
        click.echo(f"{len(frame)} runs -> {output} ({fmt})")
