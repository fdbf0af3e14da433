"""The HTML shell every mavcal report shares: the page with its style, and embedded figures."""

from __future__ import annotations

import base64
import html

from .figures import Figure

_STYLE = """body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 1em 0; } th, td { padding: 0.25em 0.8em; text-align: left; border-bottom: 1px solid #ddd; }
figure { margin: 2em 0; } img { max-width: 100%; } figcaption { color: #555; font-size: 0.9em; }"""


def figures_html(figures: list[Figure]) -> str:
    """Each figure as a ``<figure>`` with its PNG embedded (the report is one self-contained file)."""
    e = html.escape
    return "".join(
        f'<figure id="{e(f.name)}"><h2>{e(f.title)}</h2>'
        f'<img alt="{e(f.title)}" src="data:image/png;base64,{base64.b64encode(f.png).decode()}">'
        f"<figcaption>{e(f.caption)}</figcaption></figure>" for f in figures)


def page(title: str, body: str, extra_style: str = "") -> str:
    """A whole HTML document: ``title`` in the head, ``body`` (HTML) after the shared style."""
    style = _STYLE + ("\n" + extra_style if extra_style else "")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>\n'
            f"<style>\n{style}\n</style></head><body>\n{body}\n</body></html>\n")
