"""Record a run whatever its end: its figures when it finishes, its error when it fails."""

from __future__ import annotations

from ..errors import ExitCode, MavcalError
from .database import Store
from .records import RunContext, RunRecord


class RunLog:
    """``with RunLog(store, context) as log: ... log.finish(record)``.

    On leaving the block the finished record is written; a run that raised a MavcalError (or
    any other error) is written as outcome ``error`` with its exit code, then the error goes
    on. Ctrl-C and SIGTERM write nothing: the operator stopped the run. Without a store
    (no ``--db``) nothing is written.
    """

    def __init__(self, store: Store | None, context: RunContext):
        self.store, self.context = store, context
        self.finished: RunRecord | None = None

    def finish(self, record: RunRecord) -> None:
        self.finished = record

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if self.store is None:
            return
        if exc is None:
            if self.finished is not None:
                self.store.record(self.finished)
        elif isinstance(exc, MavcalError):
            self.store.record(self.context.error(exc, exc.exit_code))
        elif isinstance(exc, Exception):
            self.store.record(self.context.error(exc, ExitCode.INTERNAL))
