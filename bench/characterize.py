"""characterize on the simulator: device time per PWM frequency, the dead-time doubling check,
the recommendation against the measured minimum, and the physics against the truth.

Runs ``characterize`` with its default settings (friction speeds skipped, they are a separate
step) on gbm2804 with its profile's dead time and with it doubled (the same motor unit), and
on drone1306; prints markdown tables.

    python bench/characterize.py [--frequencies 32k,64k,96k,128k,192k]
"""

from __future__ import annotations

import argparse
import math
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from mavcal.characterize import CharacterizeSettings, characterize
from mavcal.device import open_device
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.sim import draw_unit


def run(profile_path: str, freqs: tuple[float, ...]):
    profile = load_profile(profile_path)
    wall = time.perf_counter()
    with open_device(f"sim://{profile_path}") as device:
        result = characterize(device, profile, CharacterizeSettings(freqs, friction_speeds_rad_s=()))
    return result.document, time.perf_counter() - wall, profile


def sweep_table(name: str, doc: dict, wall: float) -> None:
    print(f"\n### {name}: ripple components [mNm RMS] and device time per frequency\n")
    print("| PWM [kHz] | total | cogging | friction | dead time | current ripple | residual | model | device time [s] |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row, model in zip(doc["pwm_sweep"], doc["model"]["total_nm"]):
        c = row["components"]
        print(f"| {row['pwm_hz'] / 1e3:g} | {row['ripple_rms'] * 1e3:.4g} | " + " | ".join(
            f"{c[n] * 1e3:.3g}" for n in ("cogging", "friction", "dead_time", "current_ripple", "residual"))
            + f" | {model * 1e3:.4g} | {row['device_time_s']:.1f} |")
    p = doc["model"]["params"]
    print(f"\nrecommended {doc['recommended_pwm_hz'] / 1e3:.4g} kHz, measured minimum {doc['measured_minimum_pwm_hz'] / 1e3:g} kHz, "
          f"R² {doc['model']['r2']:.4f}; effective dead time {p['deadtime_effective_s'] * 1e9:.4g} ns, "
          f"inductance {p['inductance_effective_h'] * 1e3:.4g} mH; device time {doc['device_time_s']:.1f} s, "
          f"wall {wall:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frequencies", default="32k,64k,96k,128k,192k", help="PWM frequencies [Hz], k = 1000")
    args = parser.parse_args()
    freqs = tuple(float(f.rstrip("k")) * (1e3 if f.endswith("k") else 1) for f in args.frequencies.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        text = shipped_profiles()["gbm2804"].read_text()
        doubled = Path(tmp) / "gbm2804-deadtime-x2.toml"
        doubled.write_text(re.sub(r'deadtime = "100 ns"', 'deadtime = "200 ns"', text))
        base, wall_base, profile = run("gbm2804", freqs)
        double, wall_double, _ = run(str(doubled), freqs)
        drone, wall_drone, drone_profile = run("drone1306", freqs)
    sweep_table("gbm2804 (dead time 100 ns)", base, wall_base)
    sweep_table("gbm2804 with the dead time doubled (200 ns)", double, wall_double)
    sweep_table("drone1306 (dead time 80 ns)", drone, wall_drone)

    print("\n### Doubling the dead time (gbm2804, same unit): ratio doubled / base\n")
    print("| PWM [kHz] | dead time ratio (1.6-2.4) | cogging ratio (0.85-1.15) |")
    print("|---:|---:|---:|")
    for a, b in zip(base["pwm_sweep"], double["pwm_sweep"]):
        print(f"| {a['pwm_hz'] / 1e3:g} | {b['components']['dead_time'] / a['components']['dead_time']:.3f} | "
              f"{b['components']['cogging'] / a['components']['cogging']:.3f} |")

    print("\n### Recommendation against the measured minimum\n")
    print("| run | recommended [kHz] | measured minimum [kHz] | neighbours [kHz] | R² |")
    print("|---|---:|---:|---|---:|")
    for name, doc in (("gbm2804", base), ("gbm2804 dead time x2", double), ("drone1306", drone)):
        f = [row["pwm_hz"] / 1e3 for row in doc["pwm_sweep"]]
        i = f.index(doc["measured_minimum_pwm_hz"] / 1e3)
        print(f"| {name} | {doc['recommended_pwm_hz'] / 1e3:.4g} | {f[i]:g} | {f[max(i - 1, 0)]:g}-{f[min(i + 1, len(f) - 1)]:g} "
              f"| {doc['model']['r2']:.4f} |")

    print("\n### Effective parameters against the profile (the simulator's truth)\n")
    print("| run | dead time [ns] fitted | profile | inductance [mH] fitted | profile | cogging [mNm] measured | truth "
          "| eccentricity [mrad] measured | truth |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, doc, pr, t in (("gbm2804", base, profile, 100e-9), ("gbm2804 dead time x2", double, profile, 200e-9),
                             ("drone1306", drone, drone_profile, drone_profile.sim.driver.deadtime_s)):
        p, e = doc["model"]["params"], doc["model"]["uncertainties"]
        truth = draw_unit(pr, 0)
        keep = truth.cogging_orders > 1
        cogging = np.mean([row["components"]["cogging"] for row in doc["pwm_sweep"]])
        ecc = doc["encoder_eccentricity_rad"]
        print(f"| {name} | {p['deadtime_effective_s'] * 1e9:.4g} ± {e['deadtime_effective_s'] * 1e9:.2g} | {t * 1e9:g} | "
              f"{p['inductance_effective_h'] * 1e3:.4g} ± {e['inductance_effective_h'] * 1e3:.2g} | "
              f"{pr.motor.phase_inductance_h * 1e3:g} | {cogging * 1e3:.4g} | "
              f"{math.sqrt(np.sum(truth.cogging_amplitudes_nm[keep] ** 2) / 2) * 1e3:.4g} | "
              f"{ecc['value'] * 1e3:.3g} ± {ecc['stderr'] * 1e3:.1g} | {truth.eccentricity_rad * 1e3:.3g} |")
    with open_device("sim://gbm2804") as device:  # the friction step, default speeds
        fr = characterize(device, profile, CharacterizeSettings(freqs[:2])).document["friction_vs_speed"]
    truth = draw_unit(profile, 0)
    print("\n### Friction against speed (gbm2804, default speeds " + ", ".join(f"{v:g}" for v in fr["speeds_rad_s"])
          + " rad/s)\n")
    print("| | fitted | truth |\n|---|---:|---:|")
    print(f"| Coulomb [mNm] | {fr['coulomb_nm']['value'] * 1e3:.4g} ± {fr['coulomb_nm']['stderr'] * 1e3:.2g} | "
          f"{truth.coulomb_nm * 1e3:.4g} |")
    print(f"| viscous [µNm s/rad] | {fr['viscous_nm_s_per_rad']['value'] * 1e6:.3g} ± "
          f"{fr['viscous_nm_s_per_rad']['stderr'] * 1e6:.2g} | {truth.viscous_nm_s_per_rad * 1e6:.3g} |")
    print(f"| Stribeck | {'resolved' if fr['stribeck_excess_nm'] else fr['note']} | "
          f"{(truth.stiction_nm - truth.coulomb_nm) * 1e3:.3g} mNm at {profile.sim.friction.stribeck_velocity_rad_s:g} rad/s |")
    print(f"| device time [s] | {fr['device_time_s']:.1f} | |")
    per_f = np.mean([row["device_time_s"] for row in base["pwm_sweep"]])
    print(f"\ndevice time per frequency (gbm2804, defaults): {per_f:.1f} s; "
          f"wall per frequency on this machine: {wall_base / len(freqs):.2f} s "
          f"({base['device_time_s'] / wall_base:.0f}x real time incl. analysis)")
    assert math.isfinite(per_f)


if __name__ == "__main__":
    main()
