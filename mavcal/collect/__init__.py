"""Collection of cogging waveforms from a device into MCAP recordings (``mavcal collect``).

Library use, on an already open device::

    from mavcal.collect import HoldSettings, SweepSettings, collect
    settings = HoldSettings.for_profile(profile, points=64)
    summary = collect(device, profile, settings, "x.mcap", progress=None, resume=False)

One module per job: ``settings`` (parameters and profile defaults), ``hold`` and ``sweep``
(the two procedures), ``convergence`` (adaptive stop), ``recorder`` and ``safety`` (the
path of every sample into the recording, with limit checks), ``session`` (:func:`collect`).
"""

from .safety import SafetyAbort
from .session import CollectSummary, collect, settings_from_recording
from .settings import (
    HoldSettings,
    SafetyLimits,
    SweepSettings,
    default_points,
    default_sweep_speed,
)

__all__ = [
    "CollectSummary",
    "HoldSettings",
    "SafetyAbort",
    "SafetyLimits",
    "SweepSettings",
    "collect",
    "default_points",
    "default_sweep_speed",
    "settings_from_recording",
]
