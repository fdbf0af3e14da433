"""Model error against the simulator's truth: every shipped profile, several units, the
recordings ``mavcal calibrate`` and ``mavcal collect`` make by default, fitted by ``mavcal fit``.

    python bench/fit_sim.py [--profiles a,b] [--units 3] [--methods sweep,hold] [--directions both|fwd]
                            [--cache DIR] [--baseline-json FILE] [--json OUT]

Recordings are collected once into ``--cache`` (the simulator is deterministic per seed, so the
same recording serves every version of the fit) and fitted by the ``mavcal`` on PATH. For
each fit it prints the RMS of (model - truth) / RMS(truth) [%] and the model's own prediction
of that error (``remaining_ripple_rms_predicted``) beside it, with their ratio. For broadband
profiles an oracle column fits the same data with least squares on exactly the true orders.
``--baseline-json`` puts the figures of an earlier run (another version) beside these.
``--directions fwd`` collects forward only (what a user gets with ``collect --directions fwd``).
``--probe`` asks every sweep for the speed probe (``--probe-speed 1``, twice the sweep's 0.5 rad/s):
``collect`` adds it by default except on drone1306, whose dead-time orders are all LCM multiples.
For holds whose drift law was applied it also prints the share of the law's effect the model
error implies (:data:`mavcal.analysis.hold.LAW_UNCERTAINTY` is the share the prediction assumes).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mavcal.analysis.hold import LAW_UNCERTAINTY
from mavcal.device.sim import SimDevice
from mavcal.model import CoggingModel
from mavcal.profiles import load_profile
from mavcal.sim import SimMotor

PROFILES = ["gbm2804", "drone1306", "joint24n22p", "arm5208", "cm12n14p"]
COLLECT = {  # what calibrate and collect do by default
    "sweep": ["--method", "sweep", "--speed", "0.5", "--until-converged"],
    "hold": ["--method", "hold"],
}
SEED = 1


class Row(NamedTuple):
    """One fit's figures: errors as fractions of the truth's RMS; ``base*`` from --baseline-json."""

    profile: str
    method: str
    unit: int
    orders: int
    error: float
    base: float | None
    predicted: float | None
    interval: list[float] | None
    wall: float
    oracle: float | None
    base_predicted: float | None


def truth_effort(profile: str, unit: int, theta: np.ndarray) -> np.ndarray:
    """The current a perfect table holds [A], mean removed: cogging (arm5208: with its gravity
    load), divided by the torque ripple factor as the kernel applies it."""
    truth = SimDevice(SimMotor(load_profile(profile), unit=unit, seed=SEED)).motor.truth
    true = (truth.holding_effort_in_encoder_frame(theta) if profile == "arm5208"
            else truth.cogging_effort_in_encoder_frame(theta))
    return true - true.mean()


def model_errors(model_path: Path, profile: str, unit: int) -> tuple[float, float]:
    """(model error, its predicted error) of a model of the simulator's ``profile`` ``unit``, as
    fractions of the truth's RMS: RMS of (model - truth), means removed, and the model's own
    ``remaining_rms_predicted``."""
    theta = np.linspace(0, 2 * math.pi, 8192, endpoint=False)
    true = truth_effort(profile, unit, theta)
    model = CoggingModel.load(model_path)
    fitted = model.evaluate(theta)
    rms = float(np.std(true))
    return float(np.sqrt(np.mean((fitted - fitted.mean() - true) ** 2))) / rms, model.remaining_rms_predicted() / rms


def baseline_cells(mavcal: str, directory: Path, profile: str, unit: int, error: float) -> str:
    """Table cells for an earlier ``mavcal``'s fit of ``directory``'s recording.mcap: its model
    error and prediction (:func:`model_errors`) and ``error`` (this fit's) over its error."""
    subprocess.run([mavcal, "fit", str(directory / "recording.mcap"), "-o", str(directory / "base.json"), "--quiet"],
                   check=True)
    base, base_predicted = model_errors(directory / "base.json", profile, unit)
    return f" | {100 * base:.2f} % | {100 * base_predicted:.2f} % | {error / base:.2f}"


def oracle_error(profile: str, unit: int, recording: Path, theta: np.ndarray, true: np.ndarray) -> float:
    """RMS error / RMS truth of least squares on exactly the true orders (every order the true
    waveform ``true`` holds), on the same corrected points the fit uses: what a fit that knew the
    orders would get from these data."""
    from mavcal.analysis.fit import profile_of
    from mavcal.analysis.points import build_points
    from mavcal.analysis.selection import joint_fit
    from mavcal.analysis.sweep import MotorConstants
    from mavcal.importers import read_input

    waveform = read_input(recording)
    truth = SimDevice(SimMotor(load_profile(profile), unit=unit, seed=SEED)).motor.truth
    # the truth's own orders: the cogging's, and whatever else the true waveform holds above 1e-4 of
    # its largest order (the torque ripple's sidebands; arm5208's gravity)
    spectrum = np.abs(np.fft.rfft(true))
    orders = sorted({int(k) for k in truth.cogging_orders}
                    | {int(k) for k in np.flatnonzero(spectrum > 1e-4 * spectrum.max()) if k > 0})
    prof = profile_of([waveform])
    # the same corrected points the fit works on (its sweep correction resolves up to 2 x LCM)
    points = build_points([waveform], MotorConstants.from_profile(prof), 2 * prof.motor.cogging_fundamental)
    fit = joint_fit(points, orders)
    return float(np.sqrt(np.mean((fit.evaluate(theta) - true) ** 2)) / np.sqrt(np.mean(true**2)))


def collect(profile: str, unit: int, method: str, cache: Path, directions: str = "both", probe: bool = False) -> Path:
    probe = probe and method == "sweep"
    path = cache / (f"{profile}-u{unit}-{method}{'' if directions == 'both' else '-' + directions}"
                    f"{'-probe' if probe else ''}.mcap")
    if not path.exists():
        subprocess.run(["mavcal", "collect", "--device", f"sim://{profile}?seed={SEED}&unit={unit}", "-o", str(path),
                        "--quiet", *COLLECT[method], "--directions", directions,
                        *(("--probe-speed", "1.0") if probe else ())], check=True)
    return path


def fit(recording: Path, out: Path) -> tuple[CoggingModel, float]:
    start = time.perf_counter()
    subprocess.run(["mavcal", "fit", str(recording), "-o", str(out)], check=True, stdout=subprocess.DEVNULL)
    return CoggingModel.load(out), time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--units", type=int, default=3)
    ap.add_argument("--first-unit", type=int, default=0, help="units FIRST .. FIRST+UNITS-1 (held-out units)")
    ap.add_argument("--methods", default="sweep,hold")
    ap.add_argument("--directions", choices=("both", "fwd"), default="both")
    ap.add_argument("--probe", action="store_true", help="every sweep with the speed probe (--probe-speed 1)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/mavcal-fit-sim"))
    ap.add_argument("--baseline-json", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    baseline = json.loads(args.baseline_json.read_text()) if args.baseline_json else {}
    theta = np.linspace(0, 2 * math.pi, 1 << 15, endpoint=False)
    rows, results, law_shares = [], {}, {}
    for profile in args.profiles.split(","):
        for method in args.methods.split(","):
            for unit in range(args.first_unit, args.first_unit + args.units):
                rec = collect(profile, unit, method, args.cache, args.directions, args.probe)
                model, wall = fit(rec, rec.with_suffix(".json"))
                true = truth_effort(profile, unit, theta)
                rms = float(np.sqrt(np.mean(true**2)))
                error = float(np.sqrt(np.mean((model.evaluate(theta) - model.mean_effort * 0 - true) ** 2)) / rms)
                q = model.quality
                predicted = q.get("remaining_ripple_rms_predicted")
                predicted = None if predicted is None else predicted / rms
                interval = q.get("remaining_ripple_rms_interval")
                interval = None if interval is None else [x / rms for x in interval]
                key = f"{profile}/{method}/u{unit}"
                oracle = oracle_error(profile, unit, rec, theta, true) if load_profile(profile).require_sim().broadband.share > 0 else None
                results[key] = {"error": error, "predicted": predicted, "interval": interval,
                                "orders": len(model.harmonics), "fit_s": wall, "oracle": oracle}
                law = q.get("correction_uncertainty_rms") or 0.0
                if method == "hold" and law > 0 and predicted is not None:
                    # the prediction's mean square holds (LAW_UNCERTAINTY x the law's effect)^2: what
                    # the measured error leaves beside the rest, as a share of that effect
                    effect, rest = law / LAW_UNCERTAINTY / rms, predicted**2 - (law / rms) ** 2
                    share2 = (error**2 - rest) / effect**2
                    law_shares.setdefault(profile, []).append((unit, math.copysign(math.sqrt(abs(share2)), share2)))
                base = baseline.get(key, {}).get("error")
                base_predicted = baseline.get(key, {}).get("predicted")
                rows.append(Row(profile, method, unit, len(model.harmonics), error, base, predicted, interval, wall, oracle,
                                base_predicted))
    print("| profile | method | unit | orders | model error vs truth | baseline error | new / baseline | "
          "predicted error | predicted / measured | baseline predicted / measured | 95 % interval | truth inside | "
          "oracle (true orders) | model / oracle | fit wall s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|---:|---:|---:|")
    for profile, method, unit, n, error, base, predicted, interval, wall, oracle, base_predicted in rows:
        ratio = f"{error / base:.2f}" if base else ""
        pm = f"{predicted / error:.2f}" if predicted is not None and error > 0 else ""
        base_pm = f"{base_predicted / base:.2f}" if base_predicted is not None and base else ""
        span = "" if interval is None else f"{100 * interval[0]:.2f}-{100 * interval[1]:.2f} %"
        inside = "" if interval is None else ("yes" if interval[0] <= error <= interval[1] else "no")
        print(f"| {profile} | {method} | {unit} | {n} | {100 * error:.2f} % | "
              f"{'' if base is None else f'{100 * base:.2f} %'} | {ratio} | "
              f"{'' if predicted is None else f'{100 * predicted:.2f} %'} | {pm} | {base_pm} | {span} | {inside} | "
              f"{'' if oracle is None else f'{100 * oracle:.2f} %'} | {'' if oracle is None else f'{error / oracle:.2f}'} | "
              f"{wall:.2f} |")
    within = [0.65 <= r.predicted / r.error <= 1.35 for r in rows if r.predicted is not None and r.error > 0]
    covered = [r.interval[0] <= r.error <= r.interval[1] for r in rows if r.interval is not None]
    print(f"\npredicted within +-35 % of the true error: {sum(within)} of {len(within)}; "
          f"true error inside the 95 % interval: {sum(covered)} of {len(covered)}")
    base_within = [0.65 <= r.base_predicted / r.base <= 1.35 for r in rows if r.base_predicted is not None and r.base]
    if base_within:
        print(f"baseline: predicted within +-35 % of its true error: {sum(base_within)} of {len(base_within)}")
    if law_shares:
        print(f"\nHolds with the drift law applied: the share of its effect the model error implies, "
              f"sqrt((error^2 - predicted without it^2) / effect^2) (negative: the error is below the rest; "
              f"the prediction assumes {LAW_UNCERTAINTY:.2f})\n")
        print("| profile | units | implied share, unit by unit |")
        print("|---|---:|---|")
        for profile, shares in law_shares.items():
            print(f"| {profile} | {len(shares)} | {', '.join(f'u{u} {s:.2f}' for u, s in shares)} |")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
