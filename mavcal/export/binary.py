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
"""

from __future__ import annotations

import struct
import zlib

from ..table import UNITS, VERSION, LookupTable

MAGIC = b"MVCT"
HEADER = struct.Struct("<4sHHIBBbBfIiII8x")
HEADER_LENGTH = HEADER.size + 4
UNIT_CODES = {unit: code for code, unit in enumerate(UNITS, start=1)}


def render(table: LookupTable) -> bytes:
    payload = table.payload
    head = HEADER.pack(
        MAGIC, VERSION, HEADER_LENGTH, table.size, table.storage.code, UNIT_CODES[table.units],
        table.frame.direction, 0, table.scale, table.frame.cpr or 0, table.frame.zero_counts,
        len(payload), zlib.crc32(payload),
    )
    return head + struct.pack("<I", zlib.crc32(head)) + payload
