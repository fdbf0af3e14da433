"""Transport benchmark: round-trip latency, sustained sample-stream rate, and what a hold
collection costs over each transport against in-process (``sim://``); then collections and
``calibrate`` against the simulator running in real time with the line modelled.

The first tables run the lockstep simulator firmware on a thread of this process (so the
host and the device share the GIL and the 2 cores: the numbers are a floor for a real
link, where the device is another computer). The real-time tables run ``mavcal sim serve
--pace 1`` in its own process (a device with its own clock), each collection beside the
same one against the lock-stepped server on the same transport. Prints Markdown tables.

    python bench/transport.py [--quick] [--realtime-only | --lockstep-only]
"""

from __future__ import annotations

import argparse
import json
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np
from click.testing import CliRunner

from mavcal.cli import cli
from mavcal.device import SAMPLE_DTYPE, open_device
from mavcal.model import CoggingModel
from mavcal.profiles import load_profile
from mavcal.protocol.framing import encode_frame
from mavcal.protocol.messages import Sample
from mavcal.protocol.serial_codec import encode_device
from mavcal.sim import SimMotor
from mavcal.sim.server import SimFirmware
from mavcal.sim.server_can import CanTransport, SlcanPty
from mavcal.sim.server_odrive import ODriveSimFirmware, RawCanTransport
from mavcal.sim.server_serial import PtyTransport, SocketTransport
from mavcal.sim.transport import SimServer

SEED = 1
BAUD = 921600


def _motor():
    return SimMotor(load_profile("gbm2804"), unit=0, seed=SEED)


def serve(kind: str) -> tuple[SimServer, str]:
    """A lockstep server for ``kind`` and the URL a host opens."""
    if kind == "serial pty":
        t = PtyTransport()
        return SimServer(SimFirmware(_motor()), t, "").start(), f"serial://{t.path}"
    if kind == "serial socket":
        t = SocketTransport(0)
        return SimServer(SimFirmware(_motor()), t, "").start(), f"serial://{t.url}"
    if kind == "can virtual":
        bus = can.Bus(interface="virtual", channel="bench")
        return SimServer(SimFirmware(_motor()), CanTransport(bus, 1), "").start(), "can://virtual/bench?node=1"
    if kind == "can slcan pty":
        pty = SlcanPty()
        return (SimServer(SimFirmware(_motor()), CanTransport(pty, 1), "").start(),
                f"can://slcan/{pty.path}?node=1&bitrate=1000000&sleep_after_open=0")
    if kind == "odrive-can virtual":
        bus = can.Bus(interface="virtual", channel="bench-odrive")
        return (SimServer(ODriveSimFirmware(_motor(), node=1), RawCanTransport(bus), "").start(),
                "odrive-can://bench-odrive?node=1&interface=virtual&cpr=16384")
    raise ValueError(kind)


KINDS = ["serial pty", "serial socket", "can virtual", "can slcan pty"]


def latency(kind: str, n: int) -> tuple[float, float]:
    """Median and 95th percentile of a GET_GAINS round trip [ms] (ODrive: read_state, 4 RTR reads)."""
    server, url = serve(kind) if kind != "in-process" else (None, f"sim://gbm2804?seed={SEED}")
    try:
        with open_device(url) as device:
            call = device.gains if kind != "odrive-can virtual" else device.read_state
            times = []
            for _ in range(n):
                t = time.perf_counter()
                call()
                times.append((time.perf_counter() - t) * 1e3)
    finally:
        if server:
            server.stop()
    return statistics.median(times), float(np.percentile(times, 95))


def stream_rate(kind: str, device_s: float) -> tuple[int, float, int]:
    """Samples received, samples per wall second, samples lost (as fast as the link carries, lockstep)."""
    server, url = serve(kind) if kind != "in-process" else (None, f"sim://gbm2804?seed={SEED}")
    try:
        with open_device(url) as device:
            device.stream(0.01)  # warm up
            cycles = device.decimation(None).cycles  # the link's cap (in-process and virtual CAN: none)
            t = time.perf_counter()
            samples = device.stream(device_s)
            wall = time.perf_counter() - t
    finally:
        if server:
            server.stop()
    expected = int(round(device_s * 8000 / cycles))
    return len(samples), len(samples) / wall, expected - len(samples)


def collection(kind: str, points: int, tmp: Path) -> tuple[float, float, bytes]:
    """A hold collection: (wall s, device s, recording bytes)."""
    server, url = serve(kind) if kind != "in-process" else (None, f"sim://gbm2804?seed={SEED}")
    out = tmp / f"{kind.replace(' ', '_')}.mcap"
    try:
        t = time.perf_counter()
        result = CliRunner().invoke(cli, ["collect", "--device", url, "--profile", "gbm2804", "-o", str(out),
                                          "--points", str(points), "--quiet", "--json", "--force"])
        wall = time.perf_counter() - t
    finally:
        if server:
            server.stop()
    if result.exit_code != 0:
        raise RuntimeError(f"{kind}: {result.output}")
    return wall, json.loads(result.output)["device_time_s"], out.read_bytes()


class Served:
    """``mavcal sim serve ARGS`` in its own process; ``url`` is the first line it prints."""

    def __init__(self, *args: str):
        self.process = subprocess.Popen([sys.executable, "-m", "mavcal.cli", "sim", "serve", "--seed", str(SEED), *args],
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        if not select.select([self.process.stdout], [], [], 60.0)[0]:
            self.stop()
            raise RuntimeError("mavcal sim serve printed no URL")
        self.url = self.process.stdout.readline().strip()

    def stop(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=10)
        self.process.stdout.close()


def _cli(*args) -> tuple[float, object]:
    t = time.perf_counter()
    result = CliRunner().invoke(cli, [str(a) for a in args])
    return time.perf_counter() - t, result


def served_collection(transport: tuple[str, ...], realtime: bool, options: tuple[str, ...], out: Path) -> dict:
    """Collect and fit against a served simulator: wall and device time, the model, the outcome."""
    server = Served(*transport, *(("--pace", "1") if realtime else ()))
    try:
        wall, result = _cli("collect", "--device", server.url, "--profile", "gbm2804", "-o", out / "rec.mcap",
                            "--quiet", "--json", "--force", *options)
    finally:
        server.stop()
    if result.exit_code != 0:
        return {"ok": False, "error": result.output.strip().splitlines()[-1], "wall_s": wall}
    _cli("fit", out / "rec.mcap", "-o", out / "model.json", "--quiet")
    model = json.loads((out / "model.json").read_text())
    return {"ok": True, "wall_s": wall, "device_s": json.loads(result.output)["device_time_s"], "model": model}


def _model_difference(a: dict, b: dict) -> float:
    """RMS of the difference of two models over a revolution, relative to the second's RMS."""
    x = np.linspace(0, 2 * np.pi, 8192, endpoint=False)
    ma, mb = CoggingModel.from_dict(a), CoggingModel.from_dict(b)
    return float(np.sqrt(np.mean((ma.evaluate(x) - mb.evaluate(x)) ** 2)) / mb.rms())


REALTIME_TRANSPORTS = {"serial pty 921600": ("--serial",), "slcan pty 1 Mbit/s": ("--can", "slcan")}
REALTIME_METHODS = {"sweep (defaults: 1 revolution each way at 0.31 rad/s)": ("--method", "sweep"),
                    "hold (defaults: 1024 points)": ()}


def realtime_tables() -> None:
    print("\nReal time (`mavcal sim serve --pace 1`, line modelled: 921600 baud 8N1, or CAN 1 Mbit/s with "
          "worst-case stuffing; 0.1 s TX queue) against lock-stepped, same transport, gbm2804 seed 1. "
          "A lost sample ends a collection with exit 3, so a completed run lost none.\n")
    print("| transport | method | outcome | lost samples | model vs lock-stepped [%] | friction vs lock-stepped [%] "
          "| wall / device |")
    print("|---|---|---|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for tname, transport in REALTIME_TRANSPORTS.items():
            for mname, options in REALTIME_METHODS.items():
                runs = {}
                for realtime in (False, True):
                    out = Path(tmp) / f"{len(runs)}{tname[:3]}{mname[:3]}"
                    out.mkdir()
                    runs[realtime] = served_collection(transport, realtime, options, out)
                rt, ls = runs[True], runs[False]
                if not (rt["ok"] and ls["ok"]):
                    print(f"| {tname} | {mname} | FAILED: {rt.get('error') or ls.get('error')} | — | — | — | — |")
                    continue
                f_rt, f_ls = rt["model"]["friction"]["scalar"], ls["model"]["friction"]["scalar"]
                print(f"| {tname} | {mname} | complete | 0 | {100 * _model_difference(rt['model'], ls['model']):.2f} | "
                      f"{100 * (f_rt - f_ls) / f_ls:+.1f} | {rt['wall_s'] / rt['device_s']:.3f} |")
        server = Served("--serial", "--pace", "1")
        try:
            wall, result = _cli("calibrate", "--device", server.url, "--profile", "gbm2804", "-o", Path(tmp) / "cal",
                                "--verify-points", "31", "--quiet")
        finally:
            server.stop()
        summary = json.loads((Path(tmp) / "cal" / "summary.json").read_text()) if result.exit_code in (0, 5) else None
    print("\n| calibrate, serial pty 921600, real time (--verify-points 31) | exit | device time [s] | wall [s] "
          "| wall / device |")
    print("|---|---:|---:|---:|---:|")
    if summary is None:
        print(f"| FAILED | {result.exit_code} | — | {wall:.1f} | — |")
        return
    device_s = summary["collect"]["device_time_s"] + summary["verify"]["device_time_s"]
    print(f"| collect + fit + export + verify + report | {result.exit_code} | {device_s:.1f} | {wall:.1f} | "
          f"{wall / device_s:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--realtime-only", action="store_true", help="only the real-time tables")
    parser.add_argument("--lockstep-only", action="store_true", help="only the lock-stepped tables")
    args = parser.parse_args()
    if args.realtime_only:
        realtime_tables()
        return
    n = 50 if args.quick else 300
    frame = len(encode_frame(encode_device(Sample(0, 0, np.zeros((), SAMPLE_DTYPE)))))
    print(f"Serial sample frame: {frame} bytes on the line; at {BAUD} baud 8N1 the line carries "
          f"{BAUD / 10 / frame:.0f} samples/s (target >= 1000). CAN: 10 frames per sample.\n")

    print("| transport | round trip median [ms] | p95 [ms] |")
    print("|---|---:|---:|")
    for kind in ["in-process", *KINDS, "odrive-can virtual"]:
        med, p95 = latency(kind, n if kind != "can slcan pty" else n // 3)
        label = kind + (" (read_state: 4 RTR reads)" if kind.startswith("odrive") else
                        " (GET_GAINS)" if kind != "in-process" else " (gains())")
        print(f"| {label} | {med:.3f} | {p95:.3f} |")

    print("\n| transport | samples (rate: all the link carries) | sustained [samples/s wall] | lost |")
    print("|---|---:|---:|---:|")
    for kind in ["in-process", *KINDS]:
        device_s = 0.25 if kind == "can slcan pty" else (1.0 if args.quick else 2.0)
        got, rate, lost = stream_rate(kind, device_s)
        print(f"| {kind} | {got} | {rate:,.0f} | {lost} |")

    points = 16
    print(f"\nHold collection, gbm2804 seed {SEED}, --points {points} (lockstep servers):\n")
    print("| transport | wall [s] | device [s] | device-time overhead vs in-process | wall ratio | recording equals in-process |")
    print("|---|---:|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        base_wall, base_device, base_bytes = collection("in-process", points, Path(tmp))
        print(f"| in-process | {base_wall:.2f} | {base_device:.3f} | — | 1.00 | — |")
        for kind in KINDS:
            wall, device_s, data = collection(kind, points, Path(tmp))
            print(f"| {kind} | {wall:.2f} | {device_s:.3f} | {device_s - base_device:+.3f} s | "
                  f"{wall / base_wall:.2f} | {'yes' if data == base_bytes else 'NO'} |")
    if not args.lockstep_only:
        realtime_tables()


if __name__ == "__main__":
    main()
