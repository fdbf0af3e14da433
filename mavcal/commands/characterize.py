"""``mavcal characterize``: torque ripple against PWM frequency, its causes and the best frequency."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ..characterize import CharacterizeSettings, Measurements, analyze, measure
from ..device import open_device
from ..errors import InputError
from ..profiles import load_profile
from ..progress import make_progress
from ..report.characterize import render_characterize, summary_rows, sweep_table
from .options import (
    device_option,
    json_option,
    profile_for_device,
    profile_option,
    quiet_option,
)


def _numbers(text: str | None, flag: str, allow_none: bool = False) -> tuple[float, ...] | None:
    """'8000,16000' or '8k,16k' -> floats; 'none' -> () where allowed."""
    if text is None:
        return None
    if allow_none and text.strip().lower() == "none":
        return ()
    values = []
    for part in text.split(","):
        part = part.strip().lower()
        scale = 1e3 if part.endswith("k") else 1.0
        try:
            values.append(float(part.rstrip("k")) * scale)
        except ValueError:
            raise click.BadParameter(f"{part!r} is not a number", param_hint=flag) from None
    return tuple(values)


@click.command(name="characterize")
@device_option(required=False)
@click.option("--input", "runs_path", type=click.Path(dir_okay=False),
              help="Analyze a saved characterize-runs.npz again instead of measuring (no device).")
@profile_option()
@click.option("--pwm-frequencies", help="PWM frequencies to measure at [Hz], e.g. 24k,48k,96k.")
@click.option("-o", "--output", "outdir", required=True, type=click.Path(file_okay=False),
              help="Directory for characterize.json, characterize.html and characterize-runs.npz.")
@click.option("--slow-speed", type=click.FloatRange(min=0, min_open=True),
              help="Speed of the cogging/friction runs [rad/s] (default: the profile's sweep speed).")
@click.option("--fast-speed", type=click.FloatRange(min=0, min_open=True),
              help="Speed of the dead-time/current-ripple runs [rad/s] (default: from bus voltage, Kt and current loop).")
@click.option("--slow-revolutions", type=int, default=1, show_default=True, help="Slow-run revolutions each way.")
@click.option("--fast-time", type=click.FloatRange(min=0, min_open=True), default=4.0, show_default=True,
              help="Fast run length each way [s of device time].")
@click.option("--friction-speeds", help="Speeds for friction against speed [rad/s], or 'none' (default: 6 from slow to fast).")
@click.option("--load-torque", type=float,
              help="Known gravity load amplitude m*g*l [Nm]: estimate Kt from it (default: none, Kt from the profile).")
@click.option("--pwm-range", help="LOW,HIGH [Hz] the driver allows, for the recommendation (default: the swept range).")
@click.option("--switching-weight", type=float, default=0.0, show_default=True,
              help="Cost of switching losses: the recommendation minimizes ripple x (1 + W f / 100 kHz) [fraction].")
@quiet_option
@json_option
def command(device_url, runs_path, profile, pwm_frequencies, outdir, slow_speed, fast_speed, slow_revolutions, fast_time, friction_speeds,
            load_torque, pwm_range, switching_weight, quiet, as_json) -> None:
    """Measure torque ripple at each PWM frequency, decompose it into cogging, friction, dead
    time, PWM current ripple and a residual, fit the model and recommend a PWM frequency.

    The device's PWM frequency is restored at the end, however the run ends. Devices that
    cannot change their PWM frequency (ODrive over CAN Simple) exit 6 before anything moves.
    Every run is kept in OUTPUT/characterize-runs.npz; --input analyzes such a file again.

    Example:
      mavcal characterize --device sim://gbm2804 --pwm-frequencies 32k,64k,96k,128k -o characterize
      mavcal characterize --input characterize/characterize-runs.npz -o again
    """
    if (device_url is None) == (runs_path is None):
        raise InputError("give --device to measure or --input to analyze saved runs (one of them)")
    band = _numbers(pwm_range, "--pwm-range")
    if band is not None and len(band) != 2:
        raise click.BadParameter("give LOW,HIGH", param_hint="--pwm-range")
    measured = Measurements.load(runs_path) if runs_path else None
    if measured is not None:
        freqs = tuple(measured.pwm_hz)
    elif pwm_frequencies is None:
        raise InputError("--pwm-frequencies is required with --device")
    else:
        freqs = _numbers(pwm_frequencies, "--pwm-frequencies")
    settings = CharacterizeSettings(
        pwm_frequencies_hz=freqs, slow_speed_rad_s=slow_speed, fast_speed_rad_s=fast_speed,
        slow_revolutions=slow_revolutions, fast_s=fast_time,
        friction_speeds_rad_s=_numbers(friction_speeds, "--friction-speeds", True),
        load_nm=load_torque, pwm_range_hz=band, switching_weight=switching_weight)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    if measured is not None:
        result = analyze(measured, load_profile(profile or measured.meta["profile"]), settings)
    else:
        motor = profile_for_device(device_url, profile)
        progress = make_progress(quiet or as_json, sys.stderr)
        with open_device(device_url) as device:
            try:
                measured = measure(device, motor, settings, progress)
            finally:
                progress.close()
        measured.save(out / "characterize-runs.npz")
        result = analyze(measured, motor, settings)
    result.save(out / "characterize.json")
    render_characterize(result.document, out / "characterize.html")
    if as_json:
        click.echo(json.dumps(result.document))
        return
    head, rows = sweep_table(result.document)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    click.echo("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    for row in rows:
        click.echo("  ".join(c.rjust(w) for c, w in zip(row, widths)))
    for key, value in summary_rows(result.document):
        click.echo(f"{key}: {value}")
    click.echo(f"files: {out}/characterize.json {out}/characterize.html"
               + ("" if runs_path else f" {out}/characterize-runs.npz"))
