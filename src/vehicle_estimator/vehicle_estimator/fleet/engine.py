"""The distributed engine: Dask distributed (the ``[fleet]`` extra).

``cluster(None, n)`` starts a local cluster of ``n`` worker processes of one thread each (the
numerics are single-threaded), scheduler and workers bound to 127.0.0.1, dashboard off;
``cluster('tcp://host:8786')`` connects to a running scheduler instead (docs/fleet.md), with the
same tasks. Each worker loads the compiled numerics once, when it joins
(:func:`warm_up_plugin`), not per log.
"""
from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from typing import Any

from .errors import EngineError
from .manifest import LogSpec
from .progress import Progress
from .tasks import failed_row, full_row

#: seconds to wait for a remote scheduler
CONNECT_TIMEOUT = 30
#: the local workers' Dask settings: no statistical profiler (it samples the task thread's stack
#: every 10 ms, under the GIL, which the replay's Python stages feel); set the same in the
#: workers' configuration of a cluster (docs/fleet.md)
WORKER_CONFIG = {'distributed.worker.profile.enabled': False}


def _dask() -> Any:
    try:
        import dask.distributed as dd
    except ImportError:
        raise EngineError('the fleet tools run on Dask distributed: pip install "vehicle_estimator[fleet]"') from None
    return dd


@contextlib.contextmanager
def cluster(scheduler: str | None, workers: int, warm_configs: tuple[str, ...] = ()) -> Iterator[Any]:
    """A Dask client: on a local cluster of ``workers`` processes, or on the scheduler at
    ``scheduler``; every worker warmed up with ``warm_configs`` (see :func:`warm_up`)."""
    dd = _dask()
    import dask
    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(dd.Client(scheduler, timeout=CONNECT_TIMEOUT))
            except (OSError, TimeoutError) as exc:
                raise EngineError(f'no Dask scheduler at {scheduler}: {exc}') from None
        else:
            if workers < 1:
                raise EngineError(f'--workers {workers}: at least 1')
            stack.enter_context(dask.config.set(WORKER_CONFIG))
            local = stack.enter_context(dd.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host='127.0.0.1',
                dashboard_address=None, worker_dashboard_address=None, silence_logs=logging.ERROR,
                # the scheduler's HTTP server (health, metrics: no dashboard) on loopback, any free port
                scheduler_kwargs={'dashboard': False, 'dashboard_address': '127.0.0.1:0'}))
            client = stack.enter_context(dd.Client(local))
        client.register_plugin(warm_up_plugin(tuple(warm_configs)))
        yield client


def warm_up(config: str) -> None:
    """Load what a replay compiles (numba's cache, the configuration's native linearisation):
    the filter's block path over a few steps, the bag reader's record walk."""
    import numpy as np

    from .. import config as cfgmod
    from ..estimator import Estimator
    est = Estimator(cfgmod.load(config))
    m = len(est.sensor_names)
    est.run_block(np.zeros((4, m)), np.zeros(4), np.full(4, 15.0))
    with contextlib.suppress(ImportError):          # without numba there is nothing to load
        from ..bags._walk import walk_records
        walk_records(np.zeros(0, np.uint8), False)


def warm_up_plugin(configs: tuple[str, ...]) -> Any:
    """A Dask worker plugin: :func:`warm_up` of each configuration when a worker starts (or
    joins later), so that no log pays for it."""
    dd = _dask()

    class WarmUp(dd.WorkerPlugin):
        name = 'vehicle-estimator-warm-up'

        def setup(self, worker: Any) -> None:
            for c in configs:
                warm_up(c)
            worker.log_event('vehicle-estimator', {'warmed_up': list(configs)})

    return WarmUp()


def run_tasks(client: Any, task: Callable[..., dict[str, Any]], specs: list[LogSpec], args: tuple,
              say: Callable[[str], None]) -> list[dict[str, Any]]:
    """``task(spec, *args)`` of every log on the cluster, as they complete; each result a row with
    its ``status`` (done, skipped, failed) taken off for the progress display. A worker that dies
    on a log (killed for memory) gives that log a failed row; the others go on."""
    dd = _dask()
    futures = {client.submit(task, s, *args, pure=False): s for s in specs}
    progress = Progress(len(specs), say)
    rows = []
    for fut in dd.as_completed(futures):
        try:
            row = fut.result()
        except Exception as exc:            # noqa: BLE001 - the worker's end, not the log's data
            row = {**full_row(failed_row(futures[fut], '', exc)), 'status': 'failed'}
        fut.release()
        status = row.pop('status')
        rows.append(row)
        progress.update(status, min(sum(len(k) for k in client.processing().values()), sum(client.nthreads().values())))
    return sorted(rows, key=lambda r: (r['vehicle'], r['log']))
