"""Binary: a little-endian image a bootloader can check before use (layout in docs/tables.md).

Header (48 bytes), then the payload (``size`` entries of ``dtype``, little-endian)::

    off  type     field
      0  char[4]  magic "MVCT"
      4  uint16   format version (1)
      6  uint16   header length in bytes (48)
      8  uint32   size (entries)
     12  uint8    dtype code: 1 float32, 2 int16, 3 int8
     13  uint8    units code: 1 A, 2 Nm, 3 duty
     14  int8     angle direction (+1 / -1)
     15  uint8    reserved (0)
     16  float32  scale (units per LSB; 1.0 for float32)
     20  uint32   encoder cpr of the angle frame (0: unknown)
     24  int32    zero_counts of the angle frame
     28  uint32   payload length in bytes
     32  uint32   CRC-32 of the payload
     36  uint8[8] reserved (0)
     44  uint32   CRC-32 of header bytes 0..43

Then, after the payload, a 128-byte trace trailer (a loader that stops after the payload
ignores it)::

    off  type      field
      0  char[4]   magic "MVTR"
      4  uint16    trailer length in bytes (128)
      6  uint16    reserved (0)
      8  char[32]  motor serial number (UTF-8, NUL-padded; empty: unknown)
     40  char[24]  calibration start, UTC "YYYY-MM-DDTHH:MM:SSZ" (empty: unknown)
     64  float32   winding temperature at calibration [degC] (NaN: unknown)
     68  char[16]  mavcal version
     84  uint8[32] model sha256 (zeros: unknown)
    116  uint8[8]  reserved (0)
    124  uint32    CRC-32 of trailer bytes 0..123
"""

from __future__ import annotations

import math
import struct
import zlib

from ..table import UNITS, VERSION, LookupTable
from .trace import table_trace

MAGIC = b"MVCT"
HEADER = struct.Struct("<4sHHIBBbBfIiII8x")
HEADER_LENGTH = HEADER.size + 4
UNIT_CODES = {unit: code for code, unit in enumerate(UNITS, start=1)}
TRACE_MAGIC = b"MVTR"
TRACE = struct.Struct("<4sHH32s24sf16s32s8x")
TRACE_LENGTH = TRACE.size + 4


def render(table: LookupTable) -> bytes:
    payload = table.payload
    head = HEADER.pack(
        MAGIC, VERSION, HEADER_LENGTH, table.size, table.storage.code, UNIT_CODES[table.units],
        table.frame.direction, 0, table.scale, table.frame.cpr or 0, table.frame.zero_counts,
        len(payload), zlib.crc32(payload),
    )
    return head + struct.pack("<I", zlib.crc32(head)) + payload + _trailer(table)


def _trailer(table: LookupTable) -> bytes:
    t = table_trace(table)
    temperature = math.nan if t["temperature_c"] is None else float(t["temperature_c"])
    digest = bytes.fromhex(t["model_sha256"]) if t["model_sha256"] else bytes(32)
    body = TRACE.pack(TRACE_MAGIC, TRACE_LENGTH, 0, _text(t["serial_number"], 32), _text(t["calibrated_utc"], 24),
                      temperature, _text(t["mavcal_version"], 16), digest)
    return body + struct.pack("<I", zlib.crc32(body))


def _text(value, size: int) -> bytes:
    """UTF-8, cut to ``size`` bytes at a character boundary (struct pads with NULs)."""
    return str(value or "").encode("utf-8")[:size].decode("utf-8", "ignore").encode("utf-8")
