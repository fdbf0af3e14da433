"""CLI start-up: wall time of `mavcal --help` and `mavcal fit --help` beside `python -c "import click"`.

Each command runs ``--runs`` times, the three interleaved so machine load hits them alike;
the table gives the median and the fastest run and each as a ratio to `import click` measured
in the same run. Target: `mavcal --help` <= 0.15 s (it imports no command module and no
numpy/scipy/matplotlib/pandas/numba; see mavcal/cli.py).

    python bench/cli_startup.py [--runs 15]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time


def wall_s(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    mavcal = shutil.which("mavcal") or sys.exit("mavcal is not on PATH (pip install -e . in this venv)")
    commands = {
        'python -c "import click"': [sys.executable, "-c", "import click"],
        "mavcal --help": [mavcal, "--help"],
        "mavcal fit --help": [mavcal, "fit", "--help"],
    }
    for cmd in commands.values():  # warm the page cache and the .pyc files
        wall_s(cmd)
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(args.runs):
        for name, cmd in commands.items():
            times[name].append(wall_s(cmd))
    base_median = statistics.median(times['python -c "import click"'])
    base_min = min(times['python -c "import click"'])
    print(f"{args.runs} runs each, interleaved; wall time per process start (python {sys.version.split()[0]})\n")
    print("| command | median [s] | fastest [s] | median / import click | fastest / import click |")
    print("|---|---|---|---|---|")
    for name, values in times.items():
        median, fastest = statistics.median(values), min(values)
        print(f"| `{name}` | {median:.3f} | {fastest:.3f} | {median / base_median:.2f} | {fastest / base_min:.2f} |")


if __name__ == "__main__":
    main()
