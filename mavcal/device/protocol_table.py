"""Compensation-table transfer over mavcal protocol: upload in CRC-checked chunks (a chunk the
device found corrupt is resent) and read back chunk by chunk, every CRC checked. A mixin of
:class:`~mavcal.device.protocol_device.ProtocolDevice`, which provides ``_request``, ``_live``,
``info``, ``retries``, ``ignored``, ``description`` and ``_max_table_size``."""

from __future__ import annotations

import zlib

import numpy as np

from ..errors import InputError
from ..protocol.messages import UNIT_CODES, Command
from .errors import DeviceProtocolError, DeviceUnsupported
from .link import TableCrcError
from .values import Capability, CompensationTable


class TableTransfer:
    """``upload_table`` and ``compensation`` for a protocol device."""

    def upload_table(self, table: CompensationTable) -> None:
        info = self.info()
        if Capability.COMPENSATION not in info.capabilities:
            raise DeviceUnsupported(f"{info.vendor} {info.model} does not support compensation")
        if table.size > self._max_table_size:
            raise InputError(f"compensation table has {table.size} values; the device holds at most {self._max_table_size}")
        if table.units not in UNIT_CODES:
            raise InputError(f"compensation table units {table.units!r}: expected one of {', '.join(UNIT_CODES)}")
        self._request(Command.TABLE_BEGIN, size=table.size, units=UNIT_CODES[table.units])
        step = self._live().table_chunk_values
        values = table.values.astype("<f4")
        for offset in range(0, table.size, step):
            chunk = values[offset : offset + step]
            crc = zlib.crc32(chunk.tobytes())
            for attempt in range(self.retries + 1):
                try:
                    self._request(Command.TABLE_CHUNK, offset=offset, crc32=crc, values=chunk)
                    break
                except TableCrcError:
                    if attempt == self.retries:
                        raise
                    self.ignored["table chunk resent"] += 1
        self._request(Command.TABLE_COMMIT, crc32=table.crc32)

    def set_compensation(self, enabled: bool) -> None:
        self._request(Command.SET_COMPENSATION, enabled=int(bool(enabled)))

    def compensation(self) -> tuple[CompensationTable | None, bool]:
        """Read the table back from the device, chunk by chunk, checking every CRC."""
        state = self._request(Command.GET_COMPENSATION).data
        enabled = bool(state["enabled"])
        if not state["size"]:
            return None, enabled
        step = self._live().table_chunk_values
        chunks = []
        for offset in range(0, state["size"], step):
            count = min(step, state["size"] - offset)
            data = self._request(Command.TABLE_READ, offset=offset, count=count).data
            raw = np.asarray(data["values"], "<f4")
            if len(raw) != count or zlib.crc32(raw.tobytes()) != data["crc32"]:
                raise DeviceProtocolError(f"{self.description}: table read at {offset} failed its CRC")
            chunks.append(raw)
        values = np.concatenate(chunks)
        if zlib.crc32(values.tobytes()) != state["crc32"]:
            raise DeviceProtocolError(f"{self.description}: the table read back does not match the device's CRC")
        return CompensationTable(values.astype(np.float64), units=self.info().effort_unit), enabled
