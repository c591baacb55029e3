"""Run a sweep's missing cases on Dask: a LocalCluster of worker processes, or an existing scheduler.

Each case is one task (`run_case`), one thread per worker process: a flight case runs its own event
loop and simulator process, a plan case is CPU-bound Python, so a worker runs one case at a time. A
task whose worker died (Dask retries it on another worker, then gives up with KilledWorker) or that
raised anyway becomes a failed row with the error; the results file is flushed as rows arrive.
"""

from __future__ import annotations

import contextlib
import logging
import os
import traceback
from collections.abc import Iterator
from typing import Any

from mavformation.progress import Progress
from mavformation.sweep import require_distributed
from mavformation.sweep.cases import Case
from mavformation.sweep.results import ResultStore
from mavformation.sweep.run_case import FlightSettings, run_case

CONNECT_TIMEOUT_S = 30.0


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A client of `scheduler`, or of a new LocalCluster with `workers` processes (default: one per core)."""
    require_distributed()
    from distributed import Client, LocalCluster  # noqa: PLC0415 - the `distributed` extra

    # Dask logs at INFO by its own configuration; here it speaks at `-v` and on errors (an unresponsive
    # event loop on a loaded box is expected, not news)
    root = logging.getLogger().level
    quiet = logging.ERROR if root >= logging.WARNING else root
    logging.getLogger("distributed").setLevel(quiet)
    if scheduler is not None:
        with Client(scheduler, timeout=CONNECT_TIMEOUT_S) as client:
            yield client
        return
    # no dashboard (it would bind a port and needs bokeh); the cluster's own logs only when they matter
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=quiet) as cluster, Client(cluster) as client:
        yield client


def _on_worker(case: Case, flights: FlightSettings) -> dict[str, Any]:
    """The case's row, with the worker that ran it (which machine, for a cluster's failures)."""
    from distributed import get_worker  # noqa: PLC0415

    return {**run_case(case, flights), "worker": get_worker().address}


def _quiet_cases(level: int) -> None:
    logging.getLogger("mavformation").setLevel(level)


def run_cases(cases: list[Case], store: ResultStore, *, workers: int | None = None,
              scheduler: str | None = None, flights: FlightSettings | None = None) -> int:
    """Run every case whose id is not in `store` yet; the number run."""
    done = store.done_ids()
    todo = [case for case in cases if case.case_id not in done]
    if not todo:
        return 0
    from distributed import as_completed  # noqa: PLC0415

    try:
        with dask_client(workers, scheduler) as client, Progress(len(todo), "sweep") as bar:
            # a case's own warnings (a link gone stale under 30 % loss) are in its row, not on the terminal
            client.run(_quiet_cases, logging.getLogger("distributed").level)
            settings = flights or FlightSettings()
            futures = {client.submit(_on_worker, case, settings, pure=False): case for case in todo}
            for future in as_completed(futures):
                case = futures[future]
                try:
                    row = future.result()
                except Exception as exc:  # the worker died under the case, or Dask could not run it
                    row = {"success": False, "reason": f"crashed: {type(exc).__name__}: {exc}",
                           "error": "".join(traceback.format_exception_only(exc)), **case.fields()}
                store.add(row)
                bar.advance()
    finally:  # Ctrl-C included: every finished row is kept for the re-run
        store.flush()
    return len(todo)
