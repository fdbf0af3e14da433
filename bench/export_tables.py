"""Table size, accuracy and vendor-format loss on the shipped profiles' nominal cogging.

For each shipped profile, the cogging harmonics of the profile (converted to A with its kt)
are a model; ``build_table`` with the defaults (``--size auto``, 1% of cogging RMS) gives the
table per dtype. Then the moteus and ODrive maps resampled from the float32 table are looked up
the way those firmwares do, against the model. Errors are % of cogging RMS over 65536 angles.
Run: ``python bench/export_tables.py``; prints Markdown tables.
"""

from __future__ import annotations

import time

import numpy as np

from mavcal.angles import AngleFrame
from mavcal.export import moteus, odrive
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.profiles import load_profile, shipped_profiles
from mavcal.table import build_table


def nominal_model(name: str) -> CoggingModel:
    profile = load_profile(name)
    kt = profile.motor.kt_nm_per_a
    harmonics = [ModelHarmonic(h.order, h.amplitude_nm / kt, h.phase_rad) for h in profile.sim.cogging]
    return CoggingModel(harmonics=harmonics, effort_unit="A", frame=AngleFrame(cpr=profile.encoder.cpr), kt_nm_per_a=kt)


def main() -> None:
    angle = 2.0 * np.pi * np.arange(65536) / 65536
    sizes = ["| profile | dtype | auto size | bytes | interpolation max | quantization max | total max | build time |",
             "|---|---|---|---|---|---|---|---|"]
    vendors = ["| profile | moteus max | moteus RMS | ODrive max | ODrive RMS |", "|---|---|---|---|---|"]
    for name in shipped_profiles():
        model = nominal_model(name)
        rms = model.rms()
        for dtype in ("float32", "int16", "int8"):
            start = time.perf_counter()
            table = build_table(model, dtype=dtype)
            elapsed = time.perf_counter() - start
            b = table.budget
            sizes.append(f"| {name} | {dtype} | {table.size} | {table.size * table.storage.itemsize} | "
                         f"{100 * b.interpolation_max / rms:.2f} % | {100 * b.quantization_max / rms:.3f} % | "
                         f"{100 * b.total_max / rms:.2f} % | {1000 * elapsed:.0f} ms |")
        table = build_table(model)
        exact = model.evaluate(angle)
        err_m = np.abs(moteus.sample(table).evaluate(angle) - exact) / rms
        err_o = np.abs(odrive.sample(table).evaluate(angle) / model.kt_nm_per_a - exact) / rms
        vendors.append(f"| {name} | {100 * err_m.max():.1f} % | {100 * np.sqrt(np.mean(err_m**2)):.1f} % | "
                       f"{100 * err_o.max():.1f} % | {100 * np.sqrt(np.mean(err_o**2)):.1f} % |")
    print("\n".join(sizes))
    print()
    print("\n".join(vendors))


if __name__ == "__main__":
    main()
