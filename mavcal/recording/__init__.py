"""MCAP recordings of a collection: the incremental writer, the reader and the recording it reads.

A recording keeps every raw sample, every hold summary and every event, so analysis can be
redone offline. Layout (documented for users in ``docs/recording.md``):

* metadata record ``mavcal``: one JSON document per key — ``mavcal`` (version), ``profile``
  (the full resolved profile), ``device`` (vendor, firmware, serial, cpr...), ``method`` (name
  and every parameter), ``plan`` (what the method derived from the start position),
  ``angle_frame`` and ``start_time`` (wall clock only on real hardware: simulator recordings
  are byte-stable per seed).
* ``/mavcal/samples``: blocks of raw samples as column arrays (per-sample JSON messages at
  8 kHz would be several times larger and slower), ``/mavcal/hold``: one message per hold
  point, ``/mavcal/sweep``: one message per finished sweep traverse, ``/mavcal/log``: events
  in Foxglove's ``foxglove.Log`` schema.
* metadata record ``mavcal.status``: written last, in a ``finally``; ``complete`` is
  ``"false"`` after an abort. A file without it (the process was killed) is truncated: the
  reader refuses it unless asked to ``recover`` what was written (``collect --resume``).

Log times are device time in ns (plus a per-session offset so they keep increasing after a
resume on a device whose clock restarted).
"""

from .reader import read_recording
from .record import Recording
from .schema import (
    FORMAT_VERSION,
    HOLD_FIELDS,
    LOG_LEVELS,
    RECORD_DTYPE,
    SAMPLE_UNITS,
    TRAVERSE_FIELDS,
    as_records,
)
from .writer import RecordingWriter

__all__ = [
    "FORMAT_VERSION", "HOLD_FIELDS", "LOG_LEVELS", "RECORD_DTYPE", "SAMPLE_UNITS", "TRAVERSE_FIELDS",
    "Recording", "RecordingWriter", "as_records", "read_recording",
]
