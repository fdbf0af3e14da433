"""Profiles in the flat layout of earlier mavcal (simulator physics beside the motor's own
fields), as recordings made then carry them: moved into the ``[sim]`` section on load, so old
recordings still fit and old profile files still load."""

from __future__ import annotations

import copy
from typing import Any

# flat section -> [sim] section it became (friction.viscous went to motor.viscous)
_MOVED = {"thermal": "thermal", "friction": "friction", "load": "load", "spread": "spread", "broadband": "broadband"}
_SIM_ENCODER = ("noise", "eccentricity")
_SIM_DRIVER = ("pwm_frequency", "pwm_resolution", "deadtime", "current_noise", "torque_ripple_6x",
               "torque_ripple_12x")


def is_flat(doc: dict[str, Any]) -> bool:
    return "cogging" in doc or any(section in doc for section in _MOVED)


def upgrade(doc: dict[str, Any]) -> dict[str, Any]:
    """The flat-layout document ``doc`` in the current layout (a new dict; ``doc`` is untouched)."""
    doc = copy.deepcopy(doc)
    sim: dict[str, Any] = {}
    for flat, section in _MOVED.items():
        if flat in doc:
            sim[section] = doc.pop(flat)
    if "viscous" in sim.get("friction", {}):
        doc.setdefault("motor", {})["viscous"] = sim["friction"].pop("viscous")
    for real, keys, section in (("encoder", _SIM_ENCODER, "encoder"), ("driver", _SIM_DRIVER, "driver")):
        moved = {k: doc.get(real, {}).pop(k) for k in keys if k in doc.get(real, {})}
        if moved:
            sim[section] = moved
    if "cogging" in doc:
        sim["cogging"] = doc.pop("cogging")
    doc["sim"] = sim
    return doc
