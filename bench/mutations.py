"""Mutation check: each listed bug, put into a copy of the code, must make a test fail.

The mutations are the ones a mutation run found surviving the suite (issue 12): a COBS
boundary, friction bin centres, the friction noise estimate, the verify noise floor, the
sweep's viscous sign and the Gauss-Newton step of the direction offset. For each, the
package and tests are copied to a scratch directory, the one line is changed there (the
working tree is never touched) and ``tests/test_mutations.py`` is run against the copy.

    python bench/mutations.py            # prints a markdown table; exit 1 if a mutant survives
    python bench/mutations.py --tests tests/test_mutations.py tests/test_fit.py
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# (name, file, original text, mutated text)
MUTATIONS = [
    ("COBS full block: >= 254 -> > 254", "mavcal/protocol/framing.py",
     "while len(block) >= 254:", "while len(block) > 254:"),
    ("friction bin centres shifted half a bin", "mavcal/analysis/friction.py",
     "centres = (np.arange(bins) + 0.5)", "centres = (np.arange(bins) + 1.0)"),
    ("friction noise_sigma x2", "mavcal/analysis/friction.py",
     "sigma = float(np.sqrt(np.var(friction[both], ddof=1) / np.mean(scale)))",
     "sigma = float(2 * np.sqrt(np.var(friction[both], ddof=1) / np.mean(scale)))"),
    ("friction noise_sigma /2", "mavcal/analysis/friction.py",
     "scale = 0.25 * (1.0 / counts[0][both]", "scale = 1.0 * (1.0 / counts[0][both]"),
    ("verify noise floor / 4 instead of / 2", "mavcal/verify_metrics.py",
     "floor = float(np.std(difference, ddof=1) / 2.0)", "floor = float(np.std(difference, ddof=1) / 4.0)"),
    ("sweep viscous drag sign flipped", "mavcal/analysis/sweep.py",
     "corrected = effort - factor[0] * unscaled - drag", "corrected = effort - factor[0] * unscaled + drag"),
    ("Gauss-Newton offset step sign flipped", "mavcal/analysis/friction.py",
     "delta += float(np.sum(w * k * r) / np.sum(w * k * k))",
     "delta -= float(np.sum(w * k * r) / np.sum(w * k * k))"),
]


def _copy(scratch: Path) -> None:
    for part in ("mavcal", "tests", "profiles", "fixtures"):
        shutil.copytree(REPO / part, scratch / part, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml",):
        shutil.copy(REPO / name, scratch / name)


def _pytest(root: Path, tests: list[str]) -> tuple[int, float]:
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                          cwd=root, capture_output=True, text=True, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    return proc.returncode, time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tests", nargs="+", default=["tests/test_mutations.py"])
    args = parser.parse_args()
    rows, survived = [], 0
    with tempfile.TemporaryDirectory(prefix="mavcal-mutants-") as tmp:
        root = Path(tmp)
        _copy(root)
        code, seconds = _pytest(root, args.tests)
        if code != 0:
            print(f"the unmutated code fails {' '.join(args.tests)} (exit {code}): fix that first")
            return 2
        rows.append(("(none: the code as it is)", "passes", seconds))
        for name, rel, original, mutated in MUTATIONS:
            path = root / rel
            text = (REPO / rel).read_text()
            if text.count(original) != 1:
                rows.append((name, f"NOT APPLIED ({rel} changed: update the mutation)", 0.0))
                survived += 1
                continue
            path.write_text(text.replace(original, mutated))
            code, seconds = _pytest(root, args.tests)
            path.write_text(text)
            caught = code == 1  # 1: tests failed; anything else (collection error...) proves nothing
            survived += not caught
            rows.append((name, "caught" if caught else f"SURVIVED (pytest exit {code})", seconds))
    print(f"mutants run against {' '.join(args.tests)}\n")
    print("| mutation | result | pytest wall [s] |")
    print("|---|---|---|")
    for name, result, seconds in rows:
        print(f"| {name} | {result} | {seconds:.1f} |")
    print(f"\n{len(MUTATIONS) - survived} of {len(MUTATIONS)} mutants caught")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
