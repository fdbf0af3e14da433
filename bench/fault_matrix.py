"""Fault and bad-input matrix: mavcal run as a hostile user would, one process per case.

Every case is a ``mavcal`` command line on a damaged, extreme or impossible input, or under a
failing file system (disk full, file too large, read-only), with the exit code the README
documents for it (2 input, 3 device, 4 fault, 5 verify failed, 6 unsupported). Each runs in
its own process with a time limit (a hang) and an address-space limit (memory blow-up), and
where a good file existed before, its bytes are compared after (data lost). Counted: cases,
as documented, exit 70, tracebacks, hangs, data lost, temp files left.

    python bench/fault_matrix.py                 # markdown counts + every case that misbehaved
    python bench/fault_matrix.py --all           # every case
    python bench/fault_matrix.py --only csv      # one group

Disk-full and read-only cases mount small tmpfs file systems (root on Linux); without the
permission they are listed as not run, never as passed.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
TIMEOUT_S = 120.0  # a case still running after this is a hang
MEMORY_LIMIT_BYTES = 3 * 2**30  # a case needing more is a memory blow-up (it then fails inside the limit)
SIM = "sim://gbm2804"
FAST_HOLD = ["--method", "hold", "--points", "16", "--approach-speed", "1.0", "--creep", "0.05"]


@dataclass
class Case:
    group: str
    name: str
    argv: list[str]
    expected: int
    keep: list[Path] = field(default_factory=list)  # files whose bytes must survive the case
    fsize: int | None = None  # RLIMIT_FSIZE for the case (EFBIG)
    needs_mount: bool = False
    stdout_has: str | None = None  # text that must be in the output as well


@dataclass
class Outcome:
    case: Case
    code: int | None  # None: hang
    seconds: float
    traceback: bool
    lost: list[str]
    temp_left: list[str]
    text_ok: bool
    skipped: str | None = None

    @property
    def documented(self) -> bool:
        return (self.skipped is None and self.code == self.case.expected and not self.traceback
                and not self.lost and not self.temp_left and self.text_ok)


def _limits(fsize: int | None):
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
    return apply


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def _temp_files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.name.endswith((".tmp", ".part"))
            or p.name.startswith(".") and p.is_file()}


def run_case(case: Case, root: Path) -> Outcome:
    before = {p: _digest(p) for p in case.keep}
    temps_before = _temp_files(root)
    started = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(REPO), "MAVCAL_DEBUG": ""}
    try:
        proc = subprocess.run([sys.executable, "-m", "mavcal.cli", *case.argv], cwd=root, capture_output=True,
                              text=True, timeout=TIMEOUT_S, preexec_fn=_limits(case.fsize), env=env)
        code, out = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        code, out = None, (exc.stdout or b"").decode(errors="replace") + (exc.stderr or b"").decode(errors="replace")
    seconds = time.perf_counter() - started
    lost = [str(p.relative_to(root)) for p, digest in before.items() if digest is not None and _digest(p) != digest]
    temp_left = sorted(_temp_files(root) - temps_before)
    text_ok = case.stdout_has is None or case.stdout_has in out
    return Outcome(case, code, seconds, "Traceback" in out, lost, temp_left, text_ok)


# --- inputs --------------------------------------------------------------------------------
def _sh(root: Path, *argv: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "mavcal.cli", *argv], cwd=root, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    if proc.returncode != 0:
        raise SystemExit(f"setup failed: mavcal {' '.join(argv)}\n{proc.stderr}")


def _write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


def _table_crc(doc: dict) -> None:
    """Give an edited float32 table the CRC of its (bad) values: only validation can catch it."""
    with np.errstate(over="ignore", invalid="ignore"):
        doc["crc32"] = zlib.crc32(np.asarray(doc["values"], dtype=float).astype("<f4").tobytes())


def _rewrite_recording(source: Path, target: Path, *, metadata=None, holds=None) -> Path:
    sys.path.insert(0, str(REPO))
    from mavcal.recording import RecordingWriter, read_recording

    rec = read_recording(source)
    if holds is not None:
        rec.holds = holds(rec.holds.copy())
    meta = json.loads(json.dumps(rec.metadata))
    writer = RecordingWriter(target, metadata(meta) if metadata else meta)
    writer.copy_from(rec)
    writer.close(rec.status)
    return target


def build_cases(root: Path, mounts: dict[str, Path | None]) -> list[Case]:
    cases: list[Case] = []
    add = cases.append
    base = root / "base"
    base.mkdir()
    good_rec = base / "hold.mcap"
    _sh(root, "collect", "--device", SIM, "-o", str(good_rec), *FAST_HOLD, "-q")
    sweep_rec = base / "sweep.mcap"  # a model needs more angles than 16 holds: a quick sweep
    _sh(root, "collect", "--device", SIM, "-o", str(sweep_rec), "--method", "sweep", "--speed", "2.0", "-q")
    _sh(root, "fit", str(sweep_rec), "-o", str(base / "model.json"))
    _sh(root, "export-table", str(base / "model.json"), "-o", str(base / "table.json"), "--format", "json",
        "--dtype", "float32")
    model = json.loads((base / "model.json").read_text())
    table = json.loads((base / "table.json").read_text())

    # verify: the table against the device, before anything moves
    def table_case(name, edit, expected=2, extra=(), text=None, crc=True):
        doc = json.loads(json.dumps(table))
        edit(doc)
        if crc:
            _table_crc(doc)
        path = _write_json(root / f"t_{len(cases)}.json", doc)
        add(Case("verify", name, ["verify", "--device", SIM, str(path), "--points", "8", "--no-sweep", "--quiet",
                                  *extra], expected, stdout_has=text))

    peak = max(abs(v) for v in table["values"])
    table_case("entries of 5 A on a 1 A motor", lambda d: d.update(values=[v * 5.0 / peak for v in d["values"]]))
    table_case("entries of 1e30 A", lambda d: d.update(values=[v * 1e30 / peak for v in d["values"]]))
    table_case("entries of 1e39 (beyond float32)", lambda d: d["values"].__setitem__(0, 1e39))
    table_case("NaN entry, valid CRC", lambda d: d["values"].__setitem__(3, float("nan")))
    table_case("inf entry, valid CRC", lambda d: d["values"].__setitem__(3, float("inf")))
    table_case("cpr 4096 on a 16384-cpr device", lambda d: d["angle_frame"].update(cpr=4096))
    table_case("cpr -5", lambda d: d["angle_frame"].update(cpr=-5))
    table_case("cpr as a string", lambda d: d["angle_frame"].update(cpr="16384"))
    table_case("direction -1", lambda d: d["angle_frame"].update(direction=-1))
    table_case("direction 0", lambda d: d["angle_frame"].update(direction=0))
    table_case("zero_counts 100", lambda d: d["angle_frame"].update(zero_counts=100))
    table_case("other device's serial (warning)", lambda d: d["provenance"]["model"].update(device_serial_number="X-1"),
               expected=0, extra=("--require-reduction", "0"), text="warning:")
    table_case("other device's serial, --strict",
               lambda d: d["provenance"]["model"].update(device_serial_number="X-1"), extra=("--strict",))
    table_case("no serial, --strict", lambda d: d["provenance"]["model"].pop("device_serial_number"),
               extra=("--strict",))
    table_case("unknown dtype", lambda d: d.update(dtype="float64"))
    table_case("unknown units", lambda d: d.update(units="furlong"))
    table_case("scale inf", lambda d: d.update(scale=float("inf")), crc=False)
    table_case("scale 0", lambda d: d.update(scale=0), crc=False)
    table_case("values as strings", lambda d: d.update(values=[str(v) for v in d["values"]]), crc=False)
    table_case("size says 8, 4096 values", lambda d: d.update(size=8), crc=False)
    table_case("size not a power of two", lambda d: d.update(values=d["values"][:1000], size=1000))
    table_case("edited value, stale CRC", lambda d: d["values"].__setitem__(0, 0.5), crc=False)
    table_case("kt -1", lambda d: d["motor"].update(kt_nm_per_a=-1.0), crc=False)
    table_case("schema of a model", lambda d: d.update(schema="mavcal.cogging-model"), crc=False)
    table_case("version 2", lambda d: d.update(version=2), crc=False)
    for name, text in {"JSON nested 100 000 deep": "[" * 100_000 + "]" * 100_000, "not JSON": "{nope",
                       "empty file": "", "a JSON number": "3"}.items():
        path = root / f"t_{len(cases)}.json"
        path.write_text(text)
        add(Case("verify", name, ["verify", "--device", SIM, str(path), "--quiet"], 2))
    add(Case("verify", "missing table file", ["verify", "--device", SIM, "nope.json", "--quiet"], 2))
    add(Case("verify", "ODrive URL, no axis on the bus", ["verify", "--device", "odrive-can://x?interface=virtual",
                                                          "--profile", "gbm2804", str(base / "table.json"), "--quiet"], 3))

    # export-table: the model's fields
    def model_case(name, edit, fmt="c"):
        doc = json.loads(json.dumps(model))
        edit(doc)
        path = _write_json(root / f"m_{len(cases)}.json", doc)
        add(Case("model", f"{name} ({fmt})", ["export-table", str(path), "-o", f"out_{len(cases)}.{fmt}",
                                              "--format", fmt], 2))

    for fmt in ("c", "bin", "json"):
        model_case("cpr -16384", lambda d: d["angle_frame"].update(cpr=-16384), fmt)
        model_case("cpr as a string", lambda d: d["angle_frame"].update(cpr="16384"), fmt)
        model_case("direction 0", lambda d: d["angle_frame"].update(direction=0), fmt)
        model_case("direction 5", lambda d: d["angle_frame"].update(direction=5), fmt)
        model_case("order 1.5", lambda d: d["harmonics"][0].update(order=1.5), fmt)
        model_case("effort_unit furlong", lambda d: d.update(effort_unit="furlong"), fmt)
    model_case("order 0", lambda d: d["harmonics"][0].update(order=0))
    model_case("order 10**9", lambda d: d["harmonics"][0].update(order=10**9))
    model_case("order true", lambda d: d["harmonics"][0].update(order=True))
    model_case("amplitude 1e308", lambda d: d["harmonics"][0].update(amplitude=1e308))
    model_case("amplitude NaN", lambda d: d["harmonics"][0].update(amplitude=float("nan")))
    model_case("phase inf", lambda d: d["harmonics"][0].update(phase_rad=float("inf")))
    model_case("mean_effort NaN", lambda d: d.update(mean_effort=float("nan")))
    model_case("mean_effort 1e308", lambda d: d.update(mean_effort=1e308))
    model_case("poles -14", lambda d: d["motor"].update(poles=-14))
    model_case("slots as a string", lambda d: d["motor"].update(slots="12"))
    model_case("kt NaN", lambda d: d["motor"].update(kt_nm_per_a=float("nan")))
    model_case("harmonics missing", lambda d: d.pop("harmonics"))
    model_case("harmonics an object", lambda d: d.update(harmonics={"order": 84}))
    model_case("harmonic a number", lambda d: d["harmonics"].__setitem__(0, 84))
    model_case("directions sideways", lambda d: d.update(directions="sideways"))
    model_case("angle_frame a list", lambda d: d.update(angle_frame=[1, 2]))
    model_case("version 2", lambda d: d.update(version=2))
    path = root / "m_deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    add(Case("model", "JSON nested 100 000 deep", ["export-table", str(path), "-o", "deep.h"], 2))

    # fit: CSV, .npy and MCAP inputs
    def csv_case(name, text, expected=2):
        path = root / f"c_{len(cases)}.csv"
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        add(Case("csv", name, ["fit", str(path), "-o", f"m_{len(cases)}_out.json"], expected))

    rows = "\n".join(f"{i * 0.01!r},{1 if i % 2 else -1},{float(0.01 * np.cos(84 * i * 0.01))!r}" for i in range(400))
    ok = "angle_rad,direction,effort\n" + rows + "\n"
    csv_case("a good file", ok, expected=0)
    csv_case("effort 1e308", ok.replace("\n0.05,", "\n0.05,").replace(rows.splitlines()[5], "0.05,1,1e308"))
    csv_case("effort -1e308", ok.replace(rows.splitlines()[5], "0.05,1,-1e308"))
    csv_case("effort inf", ok.replace(rows.splitlines()[5], "0.05,1,inf"))
    csv_case("effort 1e999", ok.replace(rows.splitlines()[5], "0.05,1,1e999"))
    csv_case("time_s 1e300", "angle_rad,direction,effort,time_s\n" + "\n".join(
        f"{r},{i * 0.001 if i != 7 else 1e300}" for i, r in enumerate(rows.splitlines())) + "\n")
    csv_case("text in effort", ok.replace(rows.splitlines()[5], "0.05,1,abc"))
    csv_case("Effort,effort", "angle_rad,direction,Effort,effort\n" + "\n".join(
        f"{r},0" for r in rows.splitlines()) + "\n")
    csv_case("effort,effort", "angle_rad,direction,effort,effort\n" + "\n".join(
        f"{r},0" for r in rows.splitlines()) + "\n")
    csv_case("no header", rows + "\n")
    csv_case("header only", "angle_rad,direction,effort\n")
    csv_case("empty", "")
    csv_case("only comments", "# a\n# b\n")
    csv_case("direction 2", ok.replace(rows.splitlines()[5], "0.05,2,0.1"))
    csv_case("angle 1e9 rad", ok.replace(rows.splitlines()[5], "1e9,1,0.1"))
    csv_case("missing effort column", "angle_rad,direction\n0,1\n1,-1\n")
    csv_case("mostly NaN", "angle_rad,direction,effort\n" + "\n".join(
        f"{i},1,{'nan' if i % 3 else 0.1}" for i in range(30)) + "\n")
    csv_case("ragged rows", ok.replace(rows.splitlines()[5], "0.05,1,0.1,7,8"))
    csv_case("binary junk", bytes(range(256)) * 4)
    csv_case("UTF-16", ok.encode("utf-16"))
    csv_case("counts without --cpr", ok.replace("angle_rad", "angle_counts"))

    def npy_case(name, make, expected=2):
        path = root / f"n_{len(cases)}.npy"
        make(path)
        add(Case("npy", name, ["fit", str(path), "--cpr", "4096", "-o", f"m_{len(cases)}_out.json"], expected))

    def huge_header(path):
        buffer = io.BytesIO()
        np.save(buffer, np.zeros(10))
        path.write_bytes(buffer.getvalue().replace(b"(10,)", b"(1099511627776,)")[:200])

    npy_case("a good map", lambda p: np.save(p, np.cos(84 * np.linspace(0, 2 * np.pi, 4096, endpoint=False))), 0)
    npy_case("200 bytes claiming 2**40 entries", huge_header)
    npy_case("entry 1e308", lambda p: np.save(p, np.r_[np.zeros(4095), 1e308]))
    npy_case("entry inf", lambda p: np.save(p, np.r_[np.zeros(4095), np.inf]))
    npy_case("object array", lambda p: np.save(p, np.array([{"a": 1}] * 8, dtype=object), allow_pickle=True))
    npy_case("2-D", lambda p: np.save(p, np.zeros((64, 64))))
    npy_case("one entry", lambda p: np.save(p, np.zeros(1)))
    npy_case("truncated", lambda p: (np.save(p, np.zeros(4096)), p.write_bytes(p.read_bytes()[:1000])))
    npy_case("strings", lambda p: np.save(p, np.array(["a"] * 8)))
    npy_case("not npy at all", lambda p: p.write_bytes(b"\x93NUMPY garbage"))

    def rec_case(name, make, expected, command="fit", text=None):
        path = root / f"r_{len(cases)}.mcap"
        make(path)
        argv = ["fit", str(path), "-o", f"m_{len(cases)}_out.json"] if command == "fit" else ["inspect", str(path)]
        add(Case("recording", f"{name} ({command})", argv, expected, stdout_has=text))

    def null_effort(path):
        def blank(holds):
            holds.loc[holds.index[2], "effort_mean"] = np.nan
            return holds
        _rewrite_recording(good_rec, path, holds=blank)

    def version(n):
        def make(path):
            def edit(meta):
                meta["mavcal"]["recording_format"] = n
                return meta
            _rewrite_recording(good_rec, path, metadata=edit)
        return make

    def flipped(path):
        raw = bytearray(good_rec.read_bytes())
        raw[len(raw) // 2] ^= 0xFF
        path.write_bytes(raw)

    def cut(path):
        raw = good_rec.read_bytes()
        path.write_bytes(raw[: len(raw) * 2 // 3])

    rec_case("null effort_mean in a hold", null_effort, 0)
    rec_case("null effort_mean in a hold", null_effort, 0, "inspect", text="without a measured effort")
    rec_case("recording_format 99", version(99), 2)
    rec_case("recording_format 99", version(99), 2, "inspect")
    rec_case("recording_format missing", version(None), 2)
    rec_case("one flipped byte", flipped, 2)
    rec_case("one flipped byte", flipped, 0, "inspect", text="CORRUPT")
    rec_case("cut at two thirds", cut, 2)
    rec_case("cut at two thirds", cut, 0, "inspect", text="TRUNCATED")
    rec_case("not MCAP", lambda p: p.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64), 2)

    # collect / calibrate: --force, write errors, device URLs
    def kept_copy(name: str) -> Path:
        path = root / name
        shutil.copy(good_rec, path)
        return path

    target = kept_copy("force.mcap")
    add(Case("collect", "--force, then the link drops", ["collect", "--device", f"{SIM}?inject=disconnect@cmd5",
                                                         "-o", str(target), *FAST_HOLD, "-q", "--force"], 3,
             keep=[target]))
    target = kept_copy("force_fault.mcap")
    add(Case("collect", "--force, then an over-current", ["collect", "--device", f"{SIM}?inject=overcurrent@cmd5",
                                                          "-o", str(target), *FAST_HOLD, "-q", "--force"], 4,
             keep=[target]))
    target = kept_copy("exists.mcap")
    add(Case("collect", "existing output without --force", ["collect", "--device", SIM, "-o", str(target),
                                                            *FAST_HOLD, "-q"], 2, keep=[target]))
    add(Case("collect", "file too large (EFBIG)", ["collect", "--device", SIM, "-o", "efbig.mcap", *FAST_HOLD, "-q"],
             2, fsize=20_000))
    half = root / "half.mcap"
    half.write_bytes(good_rec.read_bytes()[: good_rec.stat().st_size // 2])
    add(Case("collect", "--resume, file too large (EFBIG)", ["collect", "--device", SIM, "--resume", str(half), "-q"],
             2, keep=[half], fsize=good_rec.stat().st_size // 4))
    add(Case("calibrate", "file too large (EFBIG)", ["calibrate", "--device", SIM, "-o", "cal_efbig", "--quiet",
                                                     "--method", "hold", "--no-report"], 2, fsize=20_000))
    for kind in ("full", "readonly"):
        mount = mounts.get(kind)
        what = "disk full (ENOSPC)" if kind == "full" else "read-only file system (EROFS)"
        out = (mount or root / "unmounted") / "r.mcap"
        add(Case("collect", what, ["collect", "--device", SIM, "-o", str(out), *FAST_HOLD, "-q"], 2, needs_mount=True))
        add(Case("calibrate", what, ["calibrate", "--device", SIM, "-o", str((mount or root / "unmounted") / "cal"),
                                     "--quiet", "--method", "hold", "--no-report"], 2, needs_mount=True))
    full = mounts.get("full")
    if full is not None:
        resume_src = full / "resume.mcap"
        add(Case("collect", "--resume, disk full (ENOSPC)", ["collect", "--device", SIM, "--resume", str(resume_src),
                                                              "-q"], 2, keep=[resume_src], needs_mount=True))
    blocker = root / "a_file"
    blocker.write_text("x")
    add(Case("calibrate", "output inside a file", ["calibrate", "--device", SIM, "-o", str(blocker / "cal"),
                                                   "--quiet"], 2))
    for name, url in {"inject @cmd0": f"{SIM}?inject=disconnect@cmd0", "inject nonsense": f"{SIM}?inject=boom",
                      "unknown scheme": "warp://x", "unknown profile": "sim://nosuchmotor",
                      "seed -1": f"{SIM}?seed=-1", "unknown parameter": f"{SIM}?speed=9"}.items():
        add(Case("device", name, ["collect", "--device", url, "-o", "u.mcap", "-q"], 2))

    # load: inputs that are valid but large or degenerate (the fit must stay fast)
    flat = root / "flat.npy"
    np.save(flat, np.full(4096, 0.25))
    add(Case("load", "flat map, 4096 equal values", ["fit", str(flat), "--cpr", "32768", "-o", "flat.json"], 0))
    counts = root / "sweep_counts.csv"
    n = 1_000_000
    t = np.arange(n) / 1000.0
    angle = np.where(t < t[n // 2], 0.5 * t, 0.5 * (2 * t[n // 2] - t)) * 16384 / (2 * np.pi)
    direction = np.where(t < t[n // 2], 1, -1)
    effort = 0.01 * np.cos(84 * angle * 2 * np.pi / 16384) + 0.002 * direction
    np.savetxt(counts, np.column_stack([t, angle, direction, effort]), delimiter=",", fmt=["%.4f", "%.3f", "%d", "%.6f"],
               header="time_s,angle_counts,direction,effort", comments="")
    add(Case("load", "1e6-sample sweep CSV in encoder counts", ["fit", str(counts), "--cpr", "16384", "-o",
                                                                "counts.json"], 0))

    # profiles: bounds that keep the work finite (issue 13 owns profiles.py)
    source = (REPO / "profiles" / "gbm2804.toml").read_text()
    for name, (pattern, replacement) in {
        "poles 10**9": (r"poles = 14", "poles = 1000000000"),
        "slots 10**9": (r"slots = 12", "slots = 1000000000"),
        "cogging order 10**9": (r"order = 84", "order = 1000000000"),
        "loop_rate 1e12 Hz": (r'loop_rate = "8 kHz"', 'loop_rate = "1e12 Hz"'),
        "cpr 2**40": (r"cpr = 16384", "cpr = 1099511627776"),
    }.items():
        path = root / f"p_{len(cases)}.toml"
        path.write_text(re.sub(pattern, replacement, source, count=1).replace('name = "gbm2804"', 'name = "bad"'))
        add(Case("profile", f"{name}: simulated collect", ["collect", "--device", f"sim://{path}", "-o",
                                                            f"p_{len(cases)}.mcap", *FAST_HOLD, "-q"], 2))
        add(Case("profile", f"{name}: calibrate", ["calibrate", "--device", f"sim://{path}", "-o",
                                                    f"pc_{len(cases)}", "--quiet", "--no-report"], 2))
    return cases


@contextlib.contextmanager
def mounted(root: Path):
    """A 64 kB tmpfs holding a finished recording (disk full) and a read-only one; None where not allowed."""
    made: dict[str, Path | None] = {"full": None, "readonly": None}
    try:
        for kind, options in (("full", "size=64k"), ("readonly", "ro,size=64k")):
            point = root / f"mnt_{kind}"
            point.mkdir()
            if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)],
                              capture_output=True).returncode == 0:
                made[kind] = point
        yield made
    finally:
        for point in made.values():
            if point is not None:
                subprocess.run(["umount", str(point)], capture_output=True)


def _fill_for_resume(full: Path, recording: Path) -> None:
    """An interrupted recording on the full disk, and the rest of the disk filled up."""
    raw = recording.read_bytes()
    (full / "resume.mcap").write_bytes(raw[: min(len(raw) // 3, 40_000)])
    with contextlib.suppress(OSError), open(full / "filler", "wb") as handle:
        while True:
            handle.write(b"\0" * 4096)
            handle.flush()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--all", action="store_true", help="list every case, not only the ones that misbehaved")
    parser.add_argument("--only", help="run one group (verify, model, csv, npy, recording, collect, calibrate, "
                                       "device, load, profile)")
    parser.add_argument("--skip", action="append", default=[], help="leave a group out (repeatable)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="mavcal-faults-") as tmp:
        root = Path(tmp)
        with mounted(root) as mounts:
            cases = build_cases(root, mounts)
            if mounts["full"] is not None:
                _fill_for_resume(mounts["full"], root / "base" / "hold.mcap")
            if args.only:
                cases = [c for c in cases if c.group == args.only]
            cases = [c for c in cases if c.group not in args.skip]
            outcomes = []
            for case in cases:
                if case.needs_mount and not all(mounts.values()):
                    outcomes.append(Outcome(case, None, 0.0, False, [], [], True, skipped="cannot mount tmpfs"))
                    continue
                outcomes.append(run_case(case, root))
    run = [o for o in outcomes if o.skipped is None]
    counts = {
        "cases": len(outcomes),
        "run": len(run),
        "not run (no tmpfs mount)": len(outcomes) - len(run),
        "as documented": sum(o.documented for o in run),
        "exit 70": sum(o.code == 70 for o in run),
        "traceback shown": sum(o.traceback for o in run),
        "hangs (> %d s)" % TIMEOUT_S: sum(o.code is None for o in run),
        "data lost": sum(bool(o.lost) for o in run),
        "temp files left": sum(bool(o.temp_left) for o in run),
        "other exit code": sum(o.code not in (None, 70, o.case.expected) for o in run),
    }
    print(f"fault matrix: {len(outcomes)} cases, one process each, {TIMEOUT_S:g} s and "
          f"{MEMORY_LIMIT_BYTES / 2**30:g} GiB limits\n")
    print("| count | cases |\n|---|---|")
    for key, value in counts.items():
        print(f"| {key} | {value} |")
    shown = outcomes if args.all else [o for o in outcomes if not o.documented]
    if shown:
        print("\n| group | case | expected | got | s | notes |\n|---|---|---|---|---|---|")
        for o in shown:
            got = "not run" if o.skipped else ("hang" if o.code is None else str(o.code))
            notes = ", ".join(filter(None, [o.skipped, "traceback" if o.traceback else "",
                                            f"changed: {' '.join(o.lost)}" if o.lost else "",
                                            f"left: {' '.join(o.temp_left)}" if o.temp_left else "",
                                            "" if o.text_ok else f"output lacks {o.case.stdout_has!r}"]))
            print(f"| {o.case.group} | {o.case.name} | {o.case.expected} | {got} | {o.seconds:.1f} | {notes} |")
    return 0 if counts["as documented"] == counts["run"] else 1


if __name__ == "__main__":
    sys.exit(main())
