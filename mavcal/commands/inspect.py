"""``mavcal inspect``: what a recording holds, at a glance."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..recording import read_recording


@click.command(name="inspect")
@click.argument("recording", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def command(recording: Path, as_json: bool) -> None:
    """Summarize an MCAP recording: points, directions, coverage, bad points, times.

    A truncated recording (the collecting process was killed) is shown with what it holds; a
    corrupt one (damaged inside a finished file) with what was skipped.

    \b
    Example:
      mavcal inspect calibration/recording.mcap
    """
    rec = read_recording(recording, recover=True)
    info = rec.summary()
    if as_json:
        click.echo(json.dumps(info, indent=2))
        return
    state = ("CORRUPT" if rec.damage else "complete" if info["complete"]
             else "TRUNCATED" if rec.truncated else "INCOMPLETE")
    dev = info["device"]
    lines = [
        f"{info['file']}: {info['method']} recording, {state} ({info['status']})",
        f"  profile      {info['profile']}",
        f"  device       {dev['vendor']} {dev['model']}, serial {dev['serial_number']}, firmware {dev['firmware']}, "
        f"cpr {dev['cpr']}",
    ]
    if rec.damage:
        lines.append(f"  damage       {info['damage']['description']}")
    if info["method"] == "hold":
        p = info["points"]
        lines.append(f"  points       {p['recorded']} of {p['planned']} planned on a {p['grid']}-point grid, {p['good']} good"
                     + (f", {p['unmeasured']} without a measured effort or angle" if p["unmeasured"] else ""))
        for name, d in info["directions"].items():
            lines.append(f"  {name:<12} {d['points']} points, {d['good']} good, coverage {100 * d['coverage']:.1f}% of the grid")
    else:
        p = info["passes"]
        lines.append(f"  passes       {p['finished']} of {p['planned']} finished")
        for name, d in info["directions"].items():
            lines.append(f"  {name:<12} {d['traverses']} traverses, {d['samples']} samples{_context(d)}, "
                         f"coverage {100 * d['coverage']:.1f}% of 1-degree bins")
        probe = info.get("speed_probe")
        if probe:
            ways = {("fwd",): "forward", ("bwd",): "backward",
                    ("fwd", "bwd"): "each way"}.get(tuple(probe["directions"]))
            lines.append(f"  speed probe  one revolution {ways or 'planned'} at {probe['speed_rad_s']:g} rad/s: "
                         + (f"{probe['samples']} samples{_context(probe)}" if probe["finished"] else "not finished"))
    bad = info["bad_points"]
    shown = ", ".join(f"{b['point']} {'fwd' if b['direction'] > 0 else 'bwd'}" for b in bad[:10])
    lines.append(f"  bad points   {len(bad)}" + (f": {shown}" + (" ..." if len(bad) > 10 else "") if bad else ""))
    lines.append(f"  samples      {info['samples']} in {info['sessions']} session(s), unit {info['effort_unit']}")
    lines.append(f"  duration     {info['duration_s']:.3f} s; device time {info['device_time_s']:.3f} s")
    if info["converged"] is not None:
        lines.append(f"  converged    {'yes' if info['converged'] else 'no'}")
    ev = info["events"]
    lines.append(f"  events       {ev['info']} info, {ev['warning']} warnings, {ev['error'] + ev['fatal']} errors")
    click.echo("\n".join(lines))


def _context(counts: dict) -> str:
    """How many of a sweep's measured samples lie in the revolutions themselves (the progress line's
    count); the rest are the run-up context recorded beside them for the fit's filters."""
    inside = counts.get("revolution_samples")
    if inside is None or inside == counts["samples"]:
        return ""
    return f" ({inside} in the revolution{'s' if counts.get('traverses', 1) > 1 else ''}, the rest run-up context)"
