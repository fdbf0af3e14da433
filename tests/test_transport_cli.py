"""`mavcal sim serve` flag checking: one transport, options that belong to it, one-line errors."""

from __future__ import annotations

import pytest

from mavcal.errors import ExitCode


@pytest.mark.parametrize("args,message", [
    ((), "choose one transport"),
    (("--serial", "--can", "slcan"), "choose one transport"),
    (("--can", "slcan", "--socket", "0"), "--socket goes with --serial"),
    (("--serial", "--odrive"), "--odrive goes with --can"),
    (("--serial", "--profile", "nosuch"), "no profile named 'nosuch'"),
    (("--can", "no-such-interface"), "python-can cannot use"),
])
def test_bad_serve_flags_exit_2_with_one_line(run_cli, args, message):
    result = run_cli("sim", "serve", *args)
    assert result.exit_code == ExitCode.INPUT
    assert message in result.output and "Traceback" not in result.output


def test_speed_must_be_positive(run_cli):
    assert run_cli("sim", "serve", "--serial", "--pace", "0").exit_code == 2
