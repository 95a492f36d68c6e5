"""Where the variants run: serially in this process, on a local Dask cluster (on loopback unless
told otherwise) or on an existing scheduler."""
from __future__ import annotations

import contextlib
import os
import socket
from pathlib import Path
from typing import Callable, Iterable, Iterator, Optional

from .errors import SweepError
from .tasks import crashed_row, evaluate_variant, probe_worker


class SerialExecutor:
    """Runs variants one after the other in this process (debugging, benchmarks' baseline)."""

    description = "serial (this process)"
    n_workers = 1

    def run(self, tasks: Iterable[dict]) -> Iterator[dict]:
        for task in tasks:
            try:
                yield evaluate_variant(task)
            except Exception as exc:  # defensive: evaluate_variant catches the run's errors
                yield crashed_row(task, exc)


class DaskExecutor:
    """Submits variants to a ``distributed.Client``; yields rows as they complete."""

    def __init__(self, client, description: str = ""):
        self.client = client
        info = client.scheduler_info()
        self.n_workers = max(1, len(info.get("workers", {})))
        self.description = description or f"Dask scheduler {client.scheduler.address} ({self.n_workers} workers)"

    def run(self, tasks: Iterable[dict]) -> Iterator[dict]:
        from distributed import as_completed

        tasks = list(tasks)
        futures = {}
        for task in tasks:
            fut = self.client.submit(evaluate_variant, task, pure=False,
                                     key=f"magdrake-variant-{task['variant_id']}-{os.urandom(4).hex()}")
            futures[fut] = task
        try:
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # worker died (KilledWorker) or the task raised
                    row = crashed_row(task, exc)
                fut.release()
                yield row
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)


def default_worker_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


LOOPBACK = "127.0.0.1"


def check_listen_host(host: str) -> bool:
    """Raise :class:`SweepError` unless this machine can listen on ``host``; True when ``host``
    is a loopback address (nothing then reaches the cluster from the network)."""
    import ipaddress

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise SweepError(f"--host {host!r}: not an address or host name ({exc}); expected an address of "
                         f"this machine, e.g. 0.0.0.0 (every interface) or a LAN address such as 10.0.0.5")
    family, _, _, _, addr = infos[0]
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind(addr[:2] if family == socket.AF_INET else addr)
    except OSError as exc:
        raise SweepError(f"--host {host}: cannot listen on that address ({exc.strerror}); expected an "
                         f"address of this machine, e.g. 0.0.0.0 (every interface) or a LAN address")
    return all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback for i in infos)


def _with_port(host: str, port: int = 0) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@contextlib.contextmanager
def open_executor(workers: Optional[int] = None, scheduler: Optional[str] = None, client=None,
                  out_dir: Optional[Path] = None, log: Callable = print, host: Optional[str] = None):
    """An executor as a context manager.

    ``client``: use this ``distributed.Client`` (left open); ``scheduler``: connect to that
    address (the cluster is left running); ``workers == 0``: serial; otherwise a local cluster of
    ``workers`` processes (default one per core), ``threads_per_worker=1``, every listening
    socket (scheduler, workers, nannies, their HTTP/dashboard ports, random ports) on ``host``:
    127.0.0.1 unless given (``magdrake sweep --host``, which warns that the cluster is then
    reachable from the network).
    """
    if host is not None and (client is not None or scheduler or workers == 0):
        raise SweepError("--host applies to the local Dask cluster only (not with --scheduler or --workers 0)")
    if client is not None:
        ex = DaskExecutor(client)
        _check_workers(client, out_dir, log)
        yield ex
        return
    if scheduler:
        from distributed import Client

        c = Client(scheduler, timeout="30s")
        try:
            ex = DaskExecutor(c, f"Dask scheduler {scheduler}")
            if ex.n_workers == 0:
                log("waiting for a worker to join the scheduler ...")
            c.wait_for_workers(1, timeout=120)
            ex.n_workers = max(1, len(c.scheduler_info()["workers"]))
            ex.description = f"Dask scheduler {scheduler} ({ex.n_workers} workers)"
            _check_workers(c, out_dir, log)
            yield ex
        finally:
            c.close()
        return
    if workers == 0:
        yield SerialExecutor()
        return
    import logging

    from distributed import Client, LocalCluster

    n = workers or default_worker_count()
    host = host or LOOPBACK
    # host= binds the scheduler, nannies and workers (and the workers' HTTP ports); the scheduler's
    # dashboard takes its own address, and a bare ":0" there would listen on every interface.
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=host,
                           dashboard_address=_with_port(host), worker_dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    c = Client(cluster)
    try:
        ex = DaskExecutor(c, f"local Dask cluster, {n} worker process(es) x 1 thread at {cluster.scheduler_address}")
        _check_workers(c, out_dir, log)
        yield ex
    finally:
        c.close()
        cluster.close()


def _check_workers(client, out_dir, log) -> None:
    if out_dir is None:
        return
    probes = client.run(probe_worker, str(Path(out_dir).resolve()))
    blind = [p["host"] for p in probes.values() if not p["writable"]]
    if blind:
        log(f"warning: workers on {sorted(set(blind))} cannot write to {out_dir}: their run folders "
            f"stay on their own disks (use a shared file system for --out)")
