"""Calibration reports: HTML (self-contained) or Markdown, with PNG figures."""

from .render import FORMATS, build_figures, render_report
from .verify_result import load_verify_result

__all__ = ["FORMATS", "build_figures", "load_verify_result", "render_report"]
