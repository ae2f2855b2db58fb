"""The worker plugin of tetherlab's local Dask clusters (its own module: importing it imports
``distributed``, which :mod:`tetherlab.executor` does only when a cluster is started)."""

from __future__ import annotations

import contextlib
import signal
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin


class WorkerSetup(WorkerPlugin):  # type: ignore[misc]
    """Worker plugin of local clusters: SIGINT ignored (this process decides), die with it.

    Also applied to the worker processes a nanny starts again after one was lost."""

    name = "tetherlab-worker-setup"

    def setup(self, worker: Any) -> None:
        with contextlib.suppress(ValueError):  # only possible in the main thread
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        from tetherlab.jobs import die_with_parent

        die_with_parent()
