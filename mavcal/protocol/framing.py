"""Serial framing: COBS-encoded frames with a CRC-16, delimited by zero bytes.

On the line a frame is ``COBS(payload + crc16_le(payload)) + b"\\x00"``. COBS leaves no
zero byte inside a frame, so a receiver that joins mid-stream, or sees noise, resynchronises
at the next zero. CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
xor) is ``binascii.crc_hqx(data, 0xFFFF)``.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass

DELIMITER = b"\x00"
MAX_FRAME = 1024  # bytes of payload; longer runs between delimiters are discarded as noise


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` with no zero byte, one byte longer per 254."""
    out = bytearray()
    for block in data.split(b"\x00"):
        while len(block) >= 254:  # a full block (code 255) implies no zero after it
            out.append(255)
            out += block[:254]
            block = block[254:]
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ``ValueError`` on a malformed block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ValueError("COBS block runs past the frame")
        out += data[i + 1 : end]
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """The bytes that carry ``payload`` on the line, delimiter included."""
    return cobs_encode(payload + crc16(payload).to_bytes(2, "little")) + DELIMITER


@dataclass
class FrameStats:
    frames: int = 0
    bad_crc: int = 0  # frames whose CRC did not match (dropped)
    malformed: int = 0  # runs that were not valid COBS, too short or too long (dropped)


class FrameReader:
    """Splits a byte stream into verified payloads; corrupt frames are counted and dropped."""

    def __init__(self):
        self._buffer = bytearray()
        self.stats = FrameStats()

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the payloads of every complete, valid frame."""
        self._buffer += data
        payloads = []
        while True:
            end = self._buffer.find(0)
            if end < 0:
                if len(self._buffer) > 2 * MAX_FRAME:  # noise with no delimiter: keep the tail only
                    self.stats.malformed += 1
                    del self._buffer[:-MAX_FRAME]
                return payloads
            run = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            if not run:
                continue  # back-to-back delimiters (a sender may lead with one to resync)
            payload = self._verify(run)
            if payload is not None:
                payloads.append(payload)

    def _verify(self, run: bytes) -> bytes | None:
        if len(run) > MAX_FRAME + 8:
            self.stats.malformed += 1
            return None
        try:
            raw = cobs_decode(run)
        except ValueError:
            self.stats.malformed += 1
            return None
        if len(raw) < 3:
            self.stats.malformed += 1
            return None
        payload, crc = raw[:-2], int.from_bytes(raw[-2:], "little")
        if crc16(payload) != crc:
            self.stats.bad_crc += 1
            return None
        self.stats.frames += 1
        return payload
