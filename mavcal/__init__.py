"""mavcal: calibrate and characterize cogging torque in small brushless motors."""

__version__ = "0.1.0"
