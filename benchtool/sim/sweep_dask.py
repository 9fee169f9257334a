"""Dask execution of a sweep's chunks (the optional `sweep` extra: dask[distributed]).

`connect("local", workers, memory)` starts a LocalCluster of `workers` single-threaded processes on
127.0.0.1 (no dashboard: nothing listens beyond loopback), each allowed memory / workers;
`connect("tcp://HOST:8786", ...)` attaches to a running scheduler. Either way the sweep submits the same
pure chunk functions (benchtool.sim.chunks.run_chunk on numbers only) and merges the results in run order,
so the numbers are those of a single-process run. The workers of a remote cluster need the same benchtool
version installed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from distributed import Client, LocalCluster, as_completed  # ImportError without the extra: caller's cue


def dask_map(client: Client) -> Callable[[Callable[..., Any], list[tuple[Any, ...]]], Iterable[Any]]:
    """A map function for run_sweep: submit every task, yield results as they finish (any order)."""

    def map_fn(fn: Callable[..., Any], tasks: list[tuple[Any, ...]]) -> Iterator[Any]:
        futures = [client.submit(fn, *t, pure=False) for t in tasks]
        try:
            for fut in as_completed(futures):
                yield fut.result()
                fut.release()
        finally:
            for fut in futures:
                if not fut.done():
                    fut.cancel()

    return map_fn


def connect(
    scheduler: str, workers: int, memory_bytes: int
) -> tuple[Any, int, dict[str, Any], Callable[[], None]]:
    """(map_fn, workers, description, close) for "local" or a scheduler address."""
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            memory_limit=max(memory_bytes // workers, 256 * 2**20),
            silence_logs=40,  # logging.ERROR: the workers' chatter is not the user's business
        )
        client = Client(cluster)

        def close() -> None:
            client.close()
            cluster.close()

        return dask_map(client), workers, {"scheduler": "local", "workers": workers}, close
    client = Client(scheduler, timeout="10s")
    n = max(1, len(client.scheduler_info().get("workers", {})))
    return dask_map(client), n, {"scheduler": scheduler, "workers": n}, client.close
