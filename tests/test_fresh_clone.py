"""The suite runs from a fresh clone: no test reads data from outside the repository."""

from __future__ import annotations

import re
from pathlib import Path

from .conftest import REPO


def test_no_test_reads_beyond_the_checkout():
    """Real data the tests use lives in fixtures/real/ (with its licence), not beside the checkout."""
    outside = re.compile(r"""(\.\./|parent\.parent\.parent|["']/work/|shared[/]data)""")
    sources = [p for p in sorted((REPO / "tests").rglob("*.py")) if p.name != Path(__file__).name]
    offenders = [f"{path.name}:{n}" for path in sources
                 for n, line in enumerate(path.read_text().splitlines(), 1) if outside.search(line)]
    assert offenders == []
    assert any((REPO / "fixtures" / "real").iterdir())
