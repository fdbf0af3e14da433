"""c-series size and accuracy: the calibration model of every shipped profile as a C harmonic
series, compiled with gcc -Os, against the lookup table ``calibrate`` writes for it.

For each profile and unit (``sim://PROFILE?unit=U``, the model ``mavcal calibrate`` writes;
no verify, no report): build the series at the default budget (1 % of the cogging RMS, max over
angle), write the header and its .c, and compile the .c as a user does, ``gcc -std=c99 -Os -c``
(plus the house warnings), with both paths (the default), the float path alone
(``-DSERIES_NO_Q``) and the int32 Q path alone (``-DSERIES_NO_FLOAT``); ``size`` gives text +
data + bss of the object, .eh_frame included as ``size`` counts it, and without unwind tables
(``-fno-asynchronous-unwind-tables``) as a firmware build would have it.

    python bench/c_series.py [--profiles gbm2804,...] [--units 0,1,2]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mavcal.calibrate import CalibrateSettings, calibrate  # noqa: E402
from mavcal.device import open_device  # noqa: E402
from mavcal.export import write_series  # noqa: E402
from mavcal.export.c_series import build_series  # noqa: E402
from mavcal.model import CoggingModel  # noqa: E402
from mavcal.profiles import load_profile, shipped_profiles  # noqa: E402
from mavcal.table import load_table  # noqa: E402

FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Os", "-c"]
VARIANTS = {"both": [], "float": ["-DSERIES_NO_Q"], "int32 Q": ["-DSERIES_NO_FLOAT"]}


def object_bytes(source: Path, defines: list[str], extra: list[str]) -> int:
    obj = source.with_suffix(".o")
    subprocess.run([shutil.which("gcc") or "gcc", *FLAGS, *defines, *extra, str(source), "-o", str(obj)], check=True)
    text, data, bss = subprocess.run(["size", str(obj)], capture_output=True, text=True,
                                     check=True).stdout.splitlines()[1].split()[:3]
    return int(text) + int(data) + int(bss)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", default=",".join(shipped_profiles()))
    parser.add_argument("--units", default="0,1,2")
    args = parser.parse_args()
    print("gcc -std=c99 -Os -c, x86-64 objects; bytes = size(1) text + data + bss (with .eh_frame / "
          "with -fno-asynchronous-unwind-tables)\n")
    print("| profile | unit | model orders | series orders | max error float | max error int32 Q | RMS error "
          "| RMS allowance | both bytes | float only | int32 Q only | ops/call float | M4F cycles (est.) "
          "| table.h entries x dtype |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.profiles.split(","):
            for unit in args.units.split(","):
                workdir = Path(tmp) / f"{name}-{unit}"
                with open_device(f"sim://{name}?unit={unit}") as device:
                    calibrate(device, load_profile(name), workdir, CalibrateSettings(verify=False, report=False))
                model = CoggingModel.load(workdir / "model.json")
                table = load_table(workdir / "table.json")
                series = build_series(model)
                header = workdir / "series.h"
                write_series(series, header, "series", source=True)
                sizes = {v: "/".join(str(object_bytes(header.with_suffix(".c"), d, extra))
                                     for extra in ([], ["-fno-asynchronous-unwind-tables"]))
                         for v, d in VARIANTS.items()}
                rms = series.cogging_rms
                ops, cycles = series.cost("float")
                print(f"| {name} | {unit} | {series.model_orders} | {len(series.orders)} | "
                      f"{100 * series.max_error_float / rms:.2f} % | {100 * series.max_error_q / rms:.2f} % | "
                      f"{100 * series.rms_error / rms:.3f} % | "
                      + (f"{100 * series.allowance / rms:.3f} % | " if series.allowance is not None else "| ") +
                      f"{sizes['both']} | {sizes['float']} | {sizes['int32 Q']} | {ops} | {cycles} | "
                      f"{table.size} x {table.dtype} = {table.stored.nbytes} B |", flush=True)
    print("\nmax and RMS error: over 2^17 phases against the whole model, as a % of its cogging RMS (RMS: the "
          "worse path); RMS allowance: a third of the ripple the model predicts to leave; cycles: an "
          "estimate from the operation count, not a measurement")


if __name__ == "__main__":
    main()
