"""Property-based tests (hypothesis, derandomized so every run draws the same cases): the CSV
importer, the serial framing and the table's JSON round trip hold for inputs nobody wrote by hand."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavcal.angles import AngleFrame
from mavcal.errors import InputError
from mavcal.importers import read_csv, read_input
from mavcal.model import CoggingModel, ModelHarmonic
from mavcal.protocol.framing import MAX_FRAME, FrameReader, cobs_decode, cobs_encode, encode_frame
from mavcal.table import LookupTable, build_table

SETTINGS = settings(derandomize=True, deadline=None, max_examples=60,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


# --- CSV importer -------------------------------------------------------------------------------
rows = st.lists(st.tuples(st.floats(min_value=-60.0, max_value=60.0, allow_nan=False),
                          st.sampled_from([1, -1]), finite), min_size=1, max_size=40)


@SETTINGS
@given(rows=rows, sep=st.sampled_from([",", "\t", ";", " ", "  "]), case=st.sampled_from([str.lower, str.upper, str.title]),
       comments=st.lists(st.integers(0, 40), max_size=4), blanks=st.lists(st.integers(0, 40), max_size=3),
       extra=st.booleans())
def test_csv_reads_back_exactly_what_was_written(tmp_path_factory, rows, sep, case, comments, blanks, extra):
    names = ["angle_rad", "direction", "effort"] + (["note"] if extra else [])
    lines = [sep.join(case(n) for n in names)]
    for angle, direction, effort in rows:
        cells = [repr(angle), str(direction), repr(effort)] + (["x"] if extra else [])
        lines.append(sep.join(cells))
    for at in sorted(comments, reverse=True):
        lines.insert(min(at, len(lines) - 1) + 1, "# a comment, with, separators;\tinside")
    for at in sorted(blanks, reverse=True):
        lines.insert(min(at, len(lines) - 1) + 1, "")
    path = tmp_path_factory.mktemp("csv") / "data.csv"
    path.write_text("\n".join(lines) + "\n")
    wave = read_csv(path)
    assert wave.angle_rad.tolist() == [r[0] for r in rows]
    assert wave.direction.tolist() == [r[1] for r in rows]
    assert wave.effort.tolist() == [r[2] for r in rows]
    assert wave.metadata["notes"] == []


@SETTINGS
@given(rows=rows, missing=st.data())
def test_csv_missing_cells_are_skipped_and_reported_by_row(tmp_path_factory, rows, missing):
    blank = missing.draw(st.lists(st.integers(0, len(rows) - 1), unique=True, max_size=len(rows) // 2))
    lines = ["angle_rad,direction,effort"]
    for i, (angle, direction, effort) in enumerate(rows):
        lines.append(f"{angle!r},{direction},{'' if i in blank else repr(effort)}")
    path = tmp_path_factory.mktemp("csv") / "gaps.csv"
    path.write_text("\n".join(lines) + "\n")
    wave = read_csv(path)
    assert wave.effort.tolist() == [r[2] for i, r in enumerate(rows) if i not in blank]
    if blank:
        shown = ", ".join(str(i + 1) for i in sorted(blank)[:5])
        assert f"skipped {len(blank)} rows" in wave.metadata["notes"][0] and shown in wave.metadata["notes"][0]


@SETTINGS
@given(raw=st.one_of(st.binary(max_size=300),
                     st.text(alphabet=st.sampled_from(list("angle_rdiconEF,;\t #\n-+.0123456789einfa")), max_size=300)))
def test_any_file_is_a_waveform_or_one_input_error(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("junk") / "junk.csv"
    path.write_bytes(raw if isinstance(raw, bytes) else raw.encode())
    try:
        wave = read_input(path)
    except InputError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
    else:
        assert len(wave) >= 1 and np.all(np.isfinite(wave.effort)) and np.all(np.isfinite(wave.angle_rad))


# --- serial framing ----------------------------------------------------------------------------
# runs of non-zero bytes between zeros, with lengths around COBS's 254-byte block boundary
run_length = st.one_of(st.sampled_from([253, 254, 255, 507, 508, 509]), st.integers(0, 520))
zero_separated_runs = st.lists(st.tuples(run_length, st.integers(1, 255)), min_size=2, max_size=5).map(
    lambda runs: b"\x00".join(bytes([value]) * length for length, value in runs))


@SETTINGS
@given(data=st.one_of(st.binary(max_size=1200), zero_separated_runs))
def test_cobs_round_trips_any_bytes(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded and cobs_decode(encoded) == data
    assert len(encoded) <= len(data) + 1 + len(data) // 254


@SETTINGS
@given(payloads=st.lists(st.binary(min_size=1, max_size=MAX_FRAME), min_size=1, max_size=5), cuts=st.data())
def test_frames_arrive_whole_however_the_stream_is_split(payloads, cuts):
    stream = b"".join(encode_frame(p) for p in payloads)
    points = sorted(cuts.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    reader = FrameReader()
    received = []
    for start, end in zip([0, *points], [*points, len(stream)]):
        received += reader.feed(stream[start:end])
    assert received == payloads
    assert reader.stats.bad_crc == 0 and reader.stats.malformed == 0


@SETTINGS
@given(payload=st.binary(min_size=1, max_size=200), flip=st.data())
def test_a_corrupted_frame_is_dropped_and_the_next_one_arrives(payload, flip):
    frame = bytearray(encode_frame(payload))
    at = flip.draw(st.integers(0, len(frame) - 2))  # not the delimiter
    frame[at] ^= flip.draw(st.integers(1, 255))
    reader = FrameReader()
    got = reader.feed(bytes(frame) + b"\x00" + encode_frame(b"next"))
    assert got == [b"next"]  # the damaged frame never comes out, the next one does
    assert reader.stats.bad_crc + reader.stats.malformed >= 1


# --- table round trip ---------------------------------------------------------------------------
harmonics = st.lists(st.tuples(st.integers(1, 300), st.floats(1e-4, 2.0), st.floats(-math.pi, math.pi)),
                     min_size=1, max_size=6, unique_by=lambda h: h[0])


@SETTINGS
@given(harmonics=harmonics, dtype=st.sampled_from(["float32", "int16", "int8"]),
       size=st.sampled_from([256, 1024, 4096]), cpr=st.sampled_from([None, 4096, 16384, 40000]),
       zero=st.integers(-50000, 50000), direction=st.sampled_from([1, -1]))
def test_table_survives_its_json_round_trip(harmonics, dtype, size, cpr, zero, direction):
    model = CoggingModel([ModelHarmonic(k, a, p) for k, a, p in harmonics], "A",
                         AngleFrame(cpr=cpr, zero_counts=zero if cpr else 0, direction=direction), 12, 14, 0.095)
    table = build_table(model, size=size, dtype=dtype)
    back = LookupTable.from_dict(json.loads(json.dumps(table.as_dict())), "round trip")
    assert back.dtype == table.dtype and back.size == table.size and back.frame == table.frame
    assert back.scale == table.scale and back.crc32 == table.crc32
    assert np.array_equal(back.stored, table.stored)
    angles = np.linspace(-7.0, 7.0, 257)
    assert np.array_equal(back.evaluate(angles), table.evaluate(angles))
    # the model round-trips too, field for field
    again = CoggingModel.from_dict(json.loads(model.to_json()))
    assert again.as_dict() == model.as_dict()


# --- least-squares table entries ------------------------------------------------------------------
@SETTINGS
@given(nodes=st.lists(finite, min_size=2, max_size=64), step=st.sampled_from([2, 3, 8, 16]),
       wiggle=st.lists(st.tuples(st.integers(1, 200), finite), max_size=4))
def test_least_squares_entries_reproduce_a_table_and_never_lose_to_its_samples(nodes, step, wiggle):
    """A curve that is itself a table (linear between nodes) gives back its nodes; any other curve
    is followed at least as closely, in RMS over the points, as by interpolating its samples."""
    from mavcal.device import CompensationTable
    from mavcal.table import least_squares_entries

    nodes = np.asarray(nodes)
    points = 2 * np.pi * np.arange(nodes.size * step) / (nodes.size * step)
    table = CompensationTable(nodes).evaluate(points)
    assert np.allclose(least_squares_entries(table, step), nodes, atol=1e-9 * (1 + np.max(np.abs(nodes))))
    curve = table + sum(a * np.cos(k * points) for k, a in wiggle)

    def rms(values):
        return float(np.sqrt(np.mean((CompensationTable(values).evaluate(points) - curve) ** 2)))

    assert rms(least_squares_entries(curve, step)) <= rms(curve[::step]) * (1 + 1e-9) + 1e-9
