"""CSV import at scale: ``mavcal fit`` of a multi-million-row CSV, and the parser against the old one.

Target (issue 12): a 5e6-row CSV fits in <= 15 s and <= 1.5 GB. Each measurement runs in its
own process (peak RSS is that process's). ``read`` is :func:`mavcal.importers.read_input`,
``fit`` is :func:`mavcal.analysis.fit_waveforms` plus writing the model, ``mavcal fit`` is
the whole command line with interpreter start-up. The parser comparison times the previous
implementation (pandas' python engine, every cell as text, then ``to_numeric``) beside the
current C-parser path on the same file, in the same run.

    python bench/csv_import.py                  # 1e6 and 5e6 rows
    python bench/csv_import.py --rows 200000    # quicker
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parent.parent

_STAGES = """
import json, resource, sys, time
from mavcal.importers import read_input
from mavcal.analysis import fit_waveforms
t0 = time.perf_counter(); wave = read_input(sys.argv[1]); t1 = time.perf_counter()
rss_read = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
model = fit_waveforms([wave]); model.save(sys.argv[2]); t2 = time.perf_counter()
print(json.dumps({"read_s": t1 - t0, "fit_s": t2 - t1, "rss_read_mb": rss_read,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

_PARSERS = """
import io, json, sys, time
import numpy as np, pandas as pd
from mavcal.importers import read_csv
path = sys.argv[1]
t0 = time.perf_counter()
text = open(path, encoding="utf-8-sig").read()
table = pd.read_csv(io.StringIO(text), sep=",", comment="#", dtype=str, keep_default_na=False,
                    skip_blank_lines=True, engine="python", skipinitialspace=True)
old = {c: pd.to_numeric(table[c].str.strip(), errors="coerce").to_numpy(float) for c in table.columns}
t1 = time.perf_counter()
new = read_csv(path)
t2 = time.perf_counter()
assert np.array_equal(old["effort"], new.effort) and np.array_equal(old["angle_rad"], new.angle_rad)
print(json.dumps({"old_s": t1 - t0, "new_s": t2 - t1}))
"""


def write_csv(path: Path, rows: int, seed: int = 1) -> None:
    """Hold-style rows of a 12N14P motor: order 84 and 14 cogging, friction, noise (seeded)."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi, rows)
    direction = np.where(rng.random(rows) < 0.5, 1, -1)
    effort = (0.02 * np.cos(84 * angle + 0.3) + 0.005 * np.cos(14 * angle) + 0.01 * direction
              + rng.normal(0, 0.002, rows))
    pd.DataFrame({"angle_rad": angle.round(6), "direction": direction, "effort": effort.round(6)}).to_csv(
        path, index=False)


def _child(code: str, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=REPO)
    if proc.returncode:
        raise SystemExit(proc.stderr)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[1_000_000, 5_000_000])
    parser.add_argument("--compare-rows", type=int, default=1_000_000, help="rows for the old/new parser comparison")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="mavcal-csv-") as tmp:
        tmp = Path(tmp)
        for rows in args.rows:
            path = tmp / f"{rows}.csv"
            write_csv(path, rows)
            stages = _child(_STAGES, str(path), str(tmp / "m.json"))
            started = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "mavcal.cli", "fit", str(path), "-o", str(tmp / "m2.json")],
                                  capture_output=True, text=True, cwd=REPO)
            wall = time.perf_counter() - started
            if proc.returncode:
                raise SystemExit(proc.stderr)
            results.append((rows, path.stat().st_size / 1e6, stages, wall))
        path = tmp / "compare.csv"
        write_csv(path, args.compare_rows)
        parsers = _child(_PARSERS, str(path))
    print("| rows | file MB | read s | RSS after read MB | fit s | peak RSS MB | `mavcal fit` wall s | <= 15 s and <= 1.5 GB |")
    print("|---|---|---|---|---|---|---|---|")
    for rows, mb, s, wall in results:
        ok = "yes" if wall <= 15.0 and s["rss_mb"] <= 1536 else "no"
        print(f"| {rows:.0e} | {mb:.0f} | {s['read_s']:.2f} | {s['rss_read_mb']:.0f} | {s['fit_s']:.2f} | "
              f"{s['rss_mb']:.0f} | {wall:.1f} | {ok} |")
    print(f"\nparser, {args.compare_rows:.0e} rows, same file, same run: old (python engine, text cells) "
          f"{parsers['old_s']:.2f} s, new (C parser) {parsers['new_s']:.2f} s: "
          f"{parsers['old_s'] / parsers['new_s']:.0f}x faster")
    return 0


if __name__ == "__main__":
    sys.exit(main())
