"""Physics simulator of a brushless motor + FOC driver, exposed as the ``sim://`` device.

:func:`draw_unit` gives one simulated motor's ground truth (for tests and benchmarks);
:class:`SimMotor` is the simulated driver firmware running that motor in simulated time.
"""

from .motor import SimMotor
from .unit import UnitTruth, draw_unit

__all__ = ["SimMotor", "UnitTruth", "draw_unit"]
