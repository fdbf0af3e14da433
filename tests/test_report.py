"""mavcal report: the HTML embeds every figure as a non-empty PNG, the PNGs are written beside
it, Markdown links the same figures, and bad inputs are one-line errors (exit 2)."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

import pytest

from .conftest import FIXTURES

CSV = FIXTURES / "csv" / "hold_both.csv"
VERIFY = FIXTURES / "verify" / "verify-result.json"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Figures(HTMLParser):
    """Collects <figure id=...> and the <img src=...> inside each."""

    def __init__(self):
        super().__init__()
        self.figures: dict[str, list[str]] = {}
        self._current = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "figure":
            self._current = attrs.get("id")
            self.figures[self._current] = []
        elif tag == "img" and self._current is not None:
            self.figures[self._current].append(attrs.get("src", ""))

    def handle_endtag(self, tag):
        if tag == "figure":
            self._current = None


def _embedded(html_text: str) -> dict[str, bytes]:
    parser = _Figures()
    parser.feed(html_text)
    out = {}
    for name, sources in parser.figures.items():
        assert len(sources) == 1, f"figure {name} has {len(sources)} images"
        prefix = "data:image/png;base64,"
        assert sources[0].startswith(prefix), f"figure {name} is not an embedded PNG"
        out[name] = base64.b64decode(sources[0][len(prefix):], validate=True)
    return out


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    from click.testing import CliRunner

    from mavcal.cli import cli

    path = tmp_path_factory.mktemp("model") / "model.json"
    result = CliRunner().invoke(cli, ["fit", str(CSV), "--slots", "12", "--poles", "14", "-o", str(path), "-q"])
    assert result.exit_code == 0, result.output
    return path


def test_html_report_embeds_every_figure_and_writes_the_pngs(run_cli, tmp_path, model_path):
    out = tmp_path / "report.html"
    result = run_cli("report", model_path, CSV, "--verify", VERIFY, "-o", out)
    assert result.exit_code == 0, result.output
    figures = _embedded(out.read_text())
    assert set(figures) == {"waveform", "friction", "spectrum", "residual", "verify"}
    for name, png in figures.items():
        assert png.startswith(PNG_MAGIC) and len(png) > 10_000, name
        assert (tmp_path / f"report-{name}.png").read_bytes() == png
    text = out.read_text()
    for figure in ("Cogging RMS", "Friction", "Residual RMS", "Predicted ripple after compensation", "Verification"):
        assert figure in text
    low, high = json.loads(model_path.read_text())["quality"]["remaining_ripple_rms_interval"]
    assert f"95 % interval {low:.4g} A to {high:.4g} A" in text
    assert "1x LCM(12,14)" in text  # the harmonic table says why each order is there


def test_report_from_the_model_alone_draws_what_the_model_holds(run_cli, tmp_path, model_path):
    out = tmp_path / "model-only.html"
    result = run_cli("report", model_path, "-o", out)
    assert result.exit_code == 0, result.output
    figures = _embedded(out.read_text())
    assert set(figures) == {"waveform", "friction", "spectrum"}
    assert all(png.startswith(PNG_MAGIC) and len(png) > 10_000 for png in figures.values())


def test_markdown_report_links_the_same_figures(run_cli, tmp_path, model_path):
    out = tmp_path / "summary.md"
    result = run_cli("report", model_path, CSV, "--verify", VERIFY, "--format", "md", "-o", out)
    assert result.exit_code == 0, result.output
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", out.read_text())
    assert sorted(links) == sorted(f"summary-{n}.png" for n in ("waveform", "friction", "spectrum", "residual", "verify"))
    for link in links:
        assert (tmp_path / link).read_bytes().startswith(PNG_MAGIC)
    assert "| Cogging RMS |" in out.read_text()


def test_one_direction_model_has_no_friction_figure(run_cli, tmp_path):
    model = tmp_path / "fwd.json"
    assert run_cli("fit", FIXTURES / "csv" / "forward_deg.tsv", "-o", model, "-q").exit_code == 0
    out = tmp_path / "fwd.html"
    assert run_cli("report", model, FIXTURES / "csv" / "forward_deg.tsv", "-o", out).exit_code == 0
    assert set(_embedded(out.read_text())) == {"waveform", "spectrum", "residual"}


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_text("{}"), "not a mavcal verify result"),
    (lambda p: p.write_text("{not json"), "not a readable verify result"),
    (lambda p: p.write_text(json.dumps({"schema": "mavcal.verify-result", "version": 1,
                                        "hold": {"angle_rad": [0, 1], "effort_off": [1], "effort_on": [1, 2]}})),
     "differ in length"),
])
def test_bad_verify_result_exit_2(run_cli, tmp_path, model_path, make, message):
    bad = tmp_path / "verify.json"
    make(bad)
    result = run_cli("report", model_path, "--verify", bad, "-o", tmp_path / "r.html")
    assert result.exit_code == 2
    assert message in result.output and "verify.json" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "r.html").exists()


def test_bad_model_exit_2(run_cli, tmp_path):
    bad = tmp_path / "model.json"
    bad.write_text(json.dumps({"schema": "something-else"}))
    result = run_cli("report", bad, "-o", tmp_path / "r.html")
    assert result.exit_code == 2 and "not a mavcal cogging model" in result.output


# --- report fixes (issue 13) -----------------------------------------------------------------
@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures the report draws, by file name, instead of their PNGs."""
    from mavcal.report import figures

    captured = []
    monkeypatch.setattr(figures, "png", lambda fig: captured.append(fig) or PNG_MAGIC)
    return captured


def test_report_header_units_order_and_table_error(run_cli, tmp_path, model_path):
    from mavcal.export import write_table
    from mavcal.model import CoggingModel
    from mavcal.table import build_table

    model = CoggingModel.load(model_path)
    model.kt_nm_per_a = 0.095
    model.provenance["device_serial_number"] = "M-0042"
    model.save(tmp_path / "model.json")
    write_table(build_table(model, size=1024, dtype="int16"), tmp_path / "table.json", "json")
    out = tmp_path / "report.html"
    result = run_cli("report", tmp_path / "model.json", CSV, "--verify", VERIFY, "--table", tmp_path / "table.json",
                     "-o", out)
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert "table" in _embedded(text)  # the table's own error has its figure
    assert re.search(r'<p class="trace">serial M-0042, calibrated .*, mavcal [\d.]+, model sha256 [0-9a-f]{64}</p>', text)
    assert re.search(r"Cogging RMS</th><td>[\d.e-]+ A \([\d.e-]+ mNm\)", text)  # Nm beside A where Kt is known
    assert text.index("<figure") < text.index('class="harmonics"')  # figures first, the long table after


def test_verify_holds_are_points_and_axes_show_torque(drawn, model_path):
    from mavcal.model import CoggingModel
    from mavcal.report import build_figures, load_verify_result

    model = CoggingModel.load(model_path)
    model.kt_nm_per_a = 0.095
    build_figures(model, [], load_verify_result(VERIFY))
    verify = drawn[-1]
    hold = verify.axes[0]
    assert hold.get_lines() and all(line.get_linestyle() == "None" and line.get_marker() == "o"
                                    for line in hold.get_lines())
    labels = [child.get_ylabel() for fig in drawn for ax in fig.axes for child in ax.child_axes]
    assert labels.count("torque [mNm] (x Kt)") >= 2
    for fig in drawn:  # every legend sits outside its plot, beside it
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is not None:
                assert legend.get_bbox_to_anchor().x0 >= ax.get_window_extent().x1
