"""Reading the verify result JSON (written by ``mavcal verify``) for the before/after figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import check_document, read_json

SCHEMA = "mavcal.verify-result"
VERSIONS = (1, 2)  # 1 called the ripple section "hold" (it was always a hold measurement)
_SERIES = {"ripple": ("angle_rad", "effort_off", "effort_on"), "sweep": ("time_s", "velocity_off", "velocity_on")}


def load_verify_result(path: str | Path) -> dict:
    """The verify result as a dict with numpy arrays for its series; InputError if malformed."""
    path = Path(path)
    doc = read_json(path, "verify result")
    version = doc.get("version") if isinstance(doc, dict) else None
    check_document(doc, SCHEMA, version if version in VERSIONS else VERSIONS[-1], str(path), "verify result")
    if version == 1 and "hold" in doc:
        doc["ripple"] = doc.pop("hold")
        if isinstance(doc["ripple"], dict):
            doc["ripple"].setdefault("measurement", "holds")
    for section, names in _SERIES.items():
        part = doc.get(section)
        if part is None:
            continue
        if not isinstance(part, dict):
            raise InputError(f"{path}: {section} must be an object")
        arrays = []
        for name in names:
            try:
                arrays.append(np.asarray(part[name], dtype=float))
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{path}: {section}.{name} missing or not a list of numbers") from None
        if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
            raise InputError(f"{path}: {section} series {', '.join(names)} differ in length")
        part.update(zip(names, arrays))
    if doc.get("ripple") is None and doc.get("sweep") is None:
        raise InputError(f"{path}: verify result has neither a ripple nor a sweep section")
    return doc
