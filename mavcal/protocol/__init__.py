"""mavcal protocol v1: what a motor driver speaks so mavcal can calibrate it.

``messages`` is the transport-independent vocabulary; ``framing`` + ``serial_codec`` put it
on a serial line, ``can_codec`` (with ``mavcal_v1.dbc``) on classic CAN; ``client`` is the
host side every backend shares. ``docs/protocol.md`` is the specification.
"""
