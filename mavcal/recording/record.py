"""A recording as read: its metadata, samples and summaries, and the views the analysis and
the verification take of them (waveform, forward/backward pairs, sweep traverses, summary).
Reading the file is :mod:`.reader`'s job."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..angles import AngleFrame
from ..errors import InputError
from ..waveform import Waveform
from .schema import HOLD_FIELDS, LOG_LEVELS, TRAVERSE_FIELDS, TWO_PI


@dataclass
class Damage:
    """What reading skipped in a damaged recording: chunks whose CRC or compression failed
    (with their messages per channel, from the chunk's message index), a data-section CRC
    mismatch outside any chunk, or a broken record structure inside a finished file."""

    chunks: int = 0
    messages: dict[int, int] = field(default_factory=dict)  # channel id -> messages skipped
    data_crc: bool = False
    structure: bool = False

    def __bool__(self) -> bool:
        return bool(self.chunks or self.data_crc or self.structure)

    def skipped(self, topics: dict[int, str]) -> dict[str, int]:
        """Messages skipped per topic."""
        return {topics.get(c, f"channel {c}"): n for c, n in sorted(self.messages.items())}

    def describe(self, topics: dict[int, str]) -> str:
        parts = []
        if self.chunks:
            lost = ", ".join(f"{n} {t}" for t, n in self.skipped(topics).items()) or "no indexed messages"
            parts.append(f"{self.chunks} damaged chunk(s) skipped ({lost})")
        if self.data_crc and not self.chunks:
            parts.append("data-section CRC mismatch outside the chunks (metadata may be altered)")
        if self.structure:
            parts.append("record structure broken inside the file: the records after it are lost")
        return "; ".join(parts)


@dataclass
class Recording:
    """A recording as read back. See the module docstring for what each part holds."""

    path: Path
    metadata: dict[str, Any]
    status: dict[str, Any]
    samples: np.ndarray  # RECORD_DTYPE
    holds: pd.DataFrame | None  # per-point hold summaries (None for sweeps)
    traverses: pd.DataFrame | None  # per-traverse sweep summaries (None for holds)
    events: list[dict] = field(default_factory=list)
    truncated: bool = False  # the file ended early (read with recover=True)
    damage: Damage = field(default_factory=Damage)  # corruption found (read with recover=True)
    topics: dict[int, str] = field(default_factory=dict)  # MCAP channel id -> topic
    first_log_ns: int = 0
    last_log_ns: int = 0

    @property
    def complete(self) -> bool:
        return bool(self.status.get("complete")) and not self.truncated and not self.damage

    @property
    def method(self) -> str:
        return str(self.metadata["method"]["name"])

    @property
    def effort_unit(self) -> str:
        return str(self.metadata["device"].get("effort_unit", "A"))

    @property
    def device_time_s(self) -> float:
        """Device time the collection took: the span of samples in each session, summed."""
        total = 0.0
        for session in np.unique(self.samples["session"]):
            t = self.samples["time_s"][self.samples["session"] == session]
            total += float(t.max() - t.min())
        return total

    def waveform(self, probe: bool | None = None) -> Waveform:
        """Hold: one entry per good point; sweep: every sample of each finished traverse, with its
        traverse's commanded speed (``probe``: as in :meth:`sweep_samples`; None: all of them)."""
        try:
            frame = AngleFrame.from_dict(self.metadata.get("angle_frame") or {})
        except ValueError as exc:
            raise InputError(f"{self.path}: {exc}") from None
        common = dict(effort_unit=self.effort_unit, kind=self.method, source=str(self.path), frame=frame,
                      metadata=self.metadata)
        if self.method == "hold":
            good = self.holds[self.holds["ok"]] if self.holds is not None else pd.DataFrame(columns=list(HOLD_FIELDS))
            rate, error = self._hold_drift(good)
            return Waveform(
                angle_rad=good["angle_rad"].to_numpy(float),
                direction=good["direction"].to_numpy(np.int8),
                effort=good["effort_mean"].to_numpy(float),
                effort_std=good["effort_std"].to_numpy(float),
                n_samples=good["n_samples"].to_numpy(np.int64),
                temperature_c=good["temperature_c"].to_numpy(float),
                time_s=good["time_s"].to_numpy(float),
                velocity_rad_s=good["velocity_mean_rad_s"].to_numpy(float),
                effort_rate_per_s=rate,
                position_error_rad=error,
                since_arrival_s=(good["settle_s"] + (good["window_end_s"] - good["window_start_s"]) / 2)
                .to_numpy(float),
                **common,
            )
        s, speed = self._finished_traverses(probe)
        return Waveform(angle_rad=s["angle_rad"], direction=s["direction"], effort=s["effort"], time_s=s["time_s"],
                        velocity_rad_s=s["velocity_rad_s"], temperature_c=s["temperature_c"], sweep_speed_rad_s=speed,
                        **common)

    def _hold_drift(self, holds: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        """For each hold: the least-squares slope of the effort over its averaging window [effort
        unit / s] and the mean position error (setpoint - angle) [rad] from the end of its approach
        to the window's end, the stretch its rotor sat still and the integrator integrated it;
        nan where a window has fewer than 3 samples (:mod:`mavcal.analysis.hold`)."""
        rates, errors = np.full(len(holds), np.nan), np.full(len(holds), np.nan)
        for session in np.unique(holds["session"]):
            s = self.samples[self.samples["session"] == session]
            s = s[np.argsort(s["time_s"], kind="stable")]
            error = s["setpoint_rad"] - s["angle_rad"]
            rows = np.flatnonzero(holds["session"].to_numpy() == session)
            start = holds["window_start_s"].to_numpy(float)[rows]
            arrival = np.searchsorted(s["time_s"], start - holds["settle_s"].to_numpy(float)[rows], "left")
            lo = np.searchsorted(s["time_s"], start, "left")
            hi = np.searchsorted(s["time_s"], holds["window_end_s"].to_numpy(float)[rows], "right")
            for row, a, b, c in zip(rows, arrival, lo, hi):
                t = s["time_s"][b:c] - s["time_s"][b:c].mean()
                if c - b >= 3 and np.dot(t, t) > 0:
                    rates[row] = float(np.dot(t, s["effort"][b:c]) / np.dot(t, t))
                    errors[row] = float(np.mean(error[a:c]))
        return rates, errors

    def forward_backward(self, bins: int | None = None) -> pd.DataFrame:
        """Raw forward/backward pairs, without any model: one row per hold point held good in
        both directions (or, for a sweep, per angle bin that both directions crossed) with
        ``angle_rad`` (measured, mean of the two), ``effort_fwd``, ``effort_bwd``, ``effort_mean``
        (their average: friction cancels) and ``friction`` (half their difference), in the
        recording's effort unit. ``bins`` (sweeps; default: the method's ``max_order`` x 8)."""
        wave = self.waveform(probe=False)
        if self.method == "hold":
            key = np.round(np.mod(wave.angle_rad, TWO_PI) / TWO_PI * int(self.metadata["method"]["points"]))
            key = np.mod(key, int(self.metadata["method"]["points"])).astype(np.int64)
        else:
            bins = bins or 8 * int(self.metadata["method"]["max_order"])
            key = np.minimum((np.mod(wave.angle_rad, TWO_PI) / TWO_PI * bins).astype(np.int64), bins - 1)
        frame = pd.DataFrame({"key": key, "direction": wave.direction, "angle": np.mod(wave.angle_rad, TWO_PI),
                              "effort": wave.effort})
        # the wrapped angle of a bin near 0 can sit either side of 2*pi: average it as a circular mean
        frame["c"], frame["s"] = np.cos(frame["angle"]), np.sin(frame["angle"])
        per = frame.groupby(["key", "direction"])[["c", "s", "effort"]].mean().unstack("direction").dropna()
        if per.empty or 1 not in per["effort"].columns or -1 not in per["effort"].columns:
            return pd.DataFrame(columns=["angle_rad", "effort_fwd", "effort_bwd", "effort_mean", "friction"])
        angle = np.mod(np.arctan2(per["s"].sum(axis=1), per["c"].sum(axis=1)), TWO_PI)
        fwd, bwd = per["effort"][1].to_numpy(), per["effort"][-1].to_numpy()
        return pd.DataFrame({"angle_rad": angle.to_numpy(), "effort_fwd": fwd, "effort_bwd": bwd,
                             "effort_mean": 0.5 * (fwd + bwd), "friction": 0.5 * (fwd - bwd)})

    def sweep_samples(self, probe: bool | None = False) -> np.ndarray:
        """Constant-speed samples of the sweep traverses that finished (an aborted one is left out):
        ``probe`` False, those at the collection's sweep speed; True, those of its speed probe
        (traverses at another speed); None, both."""
        return self._finished_traverses(probe)[0]

    def _finished_traverses(self, probe: bool | None) -> tuple[np.ndarray, np.ndarray]:
        """The samples of :meth:`sweep_samples` and each one's commanded speed [rad/s]."""
        s = self.samples[self.samples["measure"] == 1]
        speed = np.full(len(s), np.nan)
        if self.traverses is None or self.traverses.empty:
            return s[:0], speed[:0]
        main = float(self.metadata["method"]["speed_rad_s"])
        t = self.traverses
        for session, pass_index, direction, commanded in zip(t["session"], t["pass"], t["direction"], t["speed_rad_s"]):
            at_main = math.isclose(float(commanded), main, rel_tol=1e-9)
            if probe is None or probe != at_main:
                mine = (s["session"] == session) & (s["pass"] == pass_index) & (s["direction"] == direction)
                speed[mine] = float(commanded)
        done = np.isfinite(speed)
        return s[done], speed[done]

    def summary(self) -> dict[str, Any]:
        """What ``mavcal inspect`` prints: points, directions, coverage, bad points, times."""
        method = self.metadata["method"]
        out: dict[str, Any] = {
            "file": str(self.path),
            "method": self.method,
            "complete": self.complete,
            "status": self.status.get("reason", "truncated" if self.truncated else "unknown"),
            "profile": self.metadata["profile"]["profile"]["name"],
            "device": {k: self.metadata["device"].get(k) for k in ("vendor", "model", "firmware", "serial_number", "cpr")},
            "effort_unit": self.effort_unit,
            "samples": int(len(self.samples)),
            "sessions": int(len(np.unique(self.samples["session"]))) if len(self.samples) else 0,
            "device_time_s": round(self.device_time_s, 6),
            "duration_s": round(self._duration_s(), 6),
            "converged": self.status.get("converged"),
            "events": {lvl: sum(1 for e in self.events if e.get("level") == n) for lvl, n in LOG_LEVELS.items()},
        }
        if self.method == "hold":
            holds = self.holds if self.holds is not None else pd.DataFrame(columns=list(HOLD_FIELDS))
            n = int(method["points"])
            per_direction = {}
            for d, name in ((1, "fwd"), (-1, "bwd")):
                mine = holds[holds["direction"] == d]
                if name in _directions(method) or len(mine):
                    per_direction[name] = {
                        "points": int(len(mine)),
                        "good": int(mine["ok"].sum()),
                        "coverage": round(len(set(mine[mine["ok"]]["point"].tolist())) / n, 6),
                    }
            unusable = holds["ok"] & ~(np.isfinite(holds["effort_mean"]) & np.isfinite(holds["angle_rad"]))
            out["points"] = {"grid": n, "planned": int(self.metadata.get("plan", {}).get("planned", 0)),
                             "recorded": int(len(holds)), "good": int((holds["ok"] & ~unusable).sum()),
                             "unmeasured": int(unusable.sum())}
            out["directions"] = per_direction
            bad = holds[~holds["ok"].astype(bool)] if len(holds) else holds
            out["bad_points"] = [{"point": int(p), "direction": int(d), "pass": int(k), "commanded_rad": float(a)}
                                 for p, d, k, a in zip(bad["point"], bad["direction"], bad["pass"], bad["commanded_rad"])]
        else:
            s = self.sweep_samples()
            speed = float(method["speed_rad_s"])
            traverses = self.traverses if self.traverses is not None else pd.DataFrame(columns=list(TRAVERSE_FIELDS))
            at_main = np.isclose(traverses["speed_rad_s"].to_numpy(float), speed)
            main_traverses = traverses[at_main]
            per_direction = {}
            for d, name in ((1, "fwd"), (-1, "bwd")):
                mine = s[s["direction"] == d]
                if name in _directions(method) or len(mine):
                    bins = np.unique((np.mod(mine["angle_rad"], 2 * np.pi) / (2 * np.pi) * 360).astype(int))
                    n_trav = int((main_traverses["direction"] == d).sum())
                    in_revolution = int(main_traverses["n_samples"][main_traverses["direction"] == d].sum())
                    per_direction[name] = {"traverses": n_trav, "samples": int(len(mine)),
                                           "revolution_samples": in_revolution,
                                           "coverage": round(len(bins) / 360, 6)}
            out["passes"] = {"planned": int(method["revolutions"]), "finished": int(main_traverses["pass"].nunique())}
            if method.get("probe_speed_rad_s"):
                probe = self.sweep_samples(probe=True)
                ways = [name for d, name in ((1, "fwd"), (-1, "bwd")) if (traverses["direction"][~at_main] == d).any()]
                out["speed_probe"] = {"speed_rad_s": float(method["probe_speed_rad_s"]), "directions": ways,
                                      "traverses": int((~at_main).sum()),
                                      "finished": bool((~at_main).any()), "samples": int(len(probe)),
                                      "revolution_samples": int(traverses["n_samples"][~at_main].sum())}
            out["directions"] = per_direction
            out["bad_points"] = []
        if self.damage:
            out["damage"] = {"chunks_skipped": self.damage.chunks, "messages_skipped": self.damage.skipped(self.topics),
                             "data_crc_mismatch": self.damage.data_crc, "structure_broken": self.damage.structure,
                             "description": self.damage.describe(self.topics)}
        return out

    def _duration_s(self) -> float:
        """Span of the recording's log times (device time, plus gaps between sessions)."""
        return (self.last_log_ns - self.first_log_ns) / 1e9


def _directions(method: dict) -> set[str]:
    d = method.get("directions", "both")
    return {"fwd", "bwd"} if d == "both" else {d}
