"""The mavcal error family and the exit code each kind of failure maps to.

The CLI turns any :class:`MavcalError` into a one-line message and its exit code;
library users catch the classes directly.
"""

from __future__ import annotations


class ExitCode:
    """Process exit codes, distinct per kind of failure (documented in the README)."""

    OK = 0
    INPUT = 2  # bad flags, bad files, bad profiles
    DEVICE = 3  # cannot reach or talk to the device (timeout, disconnect, protocol)
    FAULT = 4  # the device faulted or a safety limit aborted the run
    VERIFY_FAILED = 5  # verification ran but the table did not meet the requirement
    UNSUPPORTED = 6  # the device cannot do what was asked
    INTERNAL = 70  # a bug in mavcal
    INTERRUPTED = 130  # Ctrl-C
    TERMINATED = 143  # SIGTERM


class MavcalError(Exception):
    """Base of every error mavcal reports to a user."""

    exit_code = ExitCode.INTERNAL


class InputError(MavcalError):
    """Bad user input: a flag, a file, a profile, a URL."""

    exit_code = ExitCode.INPUT


class ProfileError(InputError):
    """A motor profile is missing, malformed or fails validation."""


class Terminated(BaseException):
    """Raised by the SIGTERM handler so that every ``finally`` (disarm!) runs."""
