"""Where a split run's tasks execute: several OpenCL devices of this process (one thread
each) or the workers of a Dask cluster. Both hand back futures; the drivers in
fpi_cl/distributed/run.py merge what comes back in the canonical order, so the numbers do
not depend on which executor ran a task, or when.

A task is a module-level function of fpi_cl.distributed.tasks called with picklable
arguments; it finds its device through tasks.worker_device().
"""
from __future__ import annotations

import concurrent.futures as cf
import os
import queue
import threading
from typing import Optional

from fpi_cl.errors import UserError


class TaskCancelled(Exception):
    """Raised inside a device thread (through its progress callback, between launches) once
    the run it belongs to has been cancelled: the thread stops at the next launch."""


class DevicePool:
    """One thread per OpenCL device (Device objects of this process). Tasks report progress
    as they go, and a cancelled run stops its running tasks between two launches."""

    in_process = True
    lost = ()           # errors that mean a task was lost, not that it failed

    def __init__(self, devices: list):
        from fpi_cl.distributed import tasks
        self.devices = list(devices)
        self._cancelled = threading.Event()
        free = queue.SimpleQueue()
        for d in self.devices:
            free.put(d)
        # Each thread takes one device for its lifetime.
        self._executor = cf.ThreadPoolExecutor(len(self.devices), thread_name_prefix="fpi-cl-device",
                                               initializer=lambda: tasks.bind_thread_device(free.get()))
        labels = sorted({d.label for d in self.devices})
        self.label = f"{len(self.devices)} × {labels[0]}" if len(labels) == 1 else "; ".join(labels)
        self.workers = len(self.devices)
        self.device = self.devices[0].device      # the kind (a list is of one kind): provenance

    @property
    def provenance_extra(self) -> dict:
        """What a split run adds to its outputs' provenance record."""
        return {"split": {"devices": len(self.devices)}}

    def progress(self, callback):
        """A callback for one run's tasks (a run asks for it first): serialised, and the
        point where the run's tasks stop once it is cancelled."""
        lock = threading.Lock()
        cancelled = self._cancelled = threading.Event()     # this run's, not the next one's

        def report(n: int) -> None:
            if cancelled.is_set():
                raise TaskCancelled()
            if callback is not None:
                with lock:
                    callback(n)
        return report

    def submit(self, fn, *args, priority: int = 0):
        return self._executor.submit(fn, *args)

    def as_completed(self, futures):
        return cf.as_completed(list(futures))

    def cancel(self, futures) -> None:
        self._cancelled.set()
        for f in futures:
            f.cancel()

    def close(self) -> None:
        self._cancelled.set()
        self._executor.shutdown(wait=True, cancel_futures=True)


# A LocalCluster shares this machine's cores with the tasks, so its housekeeping is slowed
# down: by default an idle 2-worker cluster takes ~0.16 of a core (the workers' 10 ms
# statistical profiler, a 20 ms event-loop tick in every process, work stealing every
# 100 ms, 0.5 s system and 0.1 s memory monitors), with these ~0.02. None of it changes
# what runs where; on a real cluster the workers' own Dask config applies (docs/cluster.md).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.scheduler.work-stealing": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class DaskPool:
    """The workers of a Dask cluster: an existing scheduler (`tcp://host:8786`, or a
    scheduler file `*.json`) or `local:N`, a LocalCluster of N single-threaded worker
    processes started here and closed with the pool. Each worker runs a task on its own
    OpenCL device (`device_spec`, else what it picks without --device: PYOPENCL_CTX, else
    the first GPU, else the first CPU). Tasks of a worker that dies are run again by
    another (the scheduler's retries); a result arrives once per task."""

    in_process = False

    def __init__(self, address: str, device_spec: Optional[str] = None):
        try:
            import distributed
        except ImportError:
            raise UserError("--scheduler needs dask and distributed (pip install 'fpi-cl[dask]')") from None
        self.device_spec = device_spec
        self._cluster = None
        text = str(address).strip()
        try:
            if text.startswith("local:"):
                n = _worker_count(text)
                import logging
                import dask
                # Config is read as the scheduler, client and workers start (the nannies
                # hand it to the worker processes), so it holds for the pool's lifetime.
                with dask.config.set(LOCAL_CLUSTER_CONFIG):
                    self._cluster = distributed.LocalCluster(
                        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                        silence_logs=logging.ERROR)
                    self.client = distributed.Client(self._cluster)
            elif text.endswith(".json"):
                if not os.path.isfile(text):     # Client would wait for it to appear
                    raise UserError(f"--scheduler: no scheduler file {text}")
                self.client = distributed.Client(scheduler_file=text, timeout="20s")
            else:
                self.client = distributed.Client(text, timeout="20s")
        except UserError:
            raise
        except (OSError, TimeoutError, ValueError) as err:
            self.close()
            raise UserError(f"--scheduler: cannot reach a Dask scheduler at '{text}' ({err})") from None
        self.address = text
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        self.device_labels = []          # the workers' devices, as their tasks report them
        self._distributed = distributed
        self.lost = (distributed.KilledWorker,)

    @property
    def device(self) -> Optional[str]:
        """The workers' device (a label: the devices are theirs, not this process's)."""
        return "; ".join(self.device_labels) or None

    @property
    def provenance_extra(self) -> dict:
        return {"split": {"scheduler": self.address, "workers": self.workers,
                          "devices": list(self.device_labels)}}

    @property
    def label(self) -> str:
        where = f"Dask {self.address} ({self.workers} worker{'s' * (self.workers != 1)})"
        return f"{where}: {'; '.join(self.device_labels)}" if self.device_labels else where

    def progress(self, callback):
        return None     # tasks on workers report when they finish, not as they go

    def submit(self, fn, *args, priority: int = 0):
        # pure=False: every call is its own task (a retry after a lost worker is the same
        # task, run again, and its result still arrives once).
        return self.client.submit(fn, *args, pure=False, priority=priority)

    def as_completed(self, futures):
        return self._distributed.as_completed(list(futures))

    def cancel(self, futures) -> None:
        self.client.cancel(list(futures))

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self._cluster
        self.client = self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _worker_count(text: str) -> int:
    n = text.split(":", 1)[1].strip()
    if not n.isdigit() or not 1 <= int(n) <= (os.cpu_count() or 1) * 8:
        raise UserError(f"--scheduler: '{text}' needs a worker count, e.g. local:2 "
                        f"(1 to {(os.cpu_count() or 1) * 8})")
    return int(n)


def open_pool(device_spec=None, scheduler: Optional[str] = None):
    """The executor for --device and --scheduler, or None for today's single-device run."""
    from fpi_cl.device.opencl import is_device_list, open_devices
    if scheduler is not None and not str(scheduler).strip():
        raise UserError("--scheduler: empty (give tcp://host:port, a scheduler file or local:N)")
    if scheduler:
        if is_device_list(device_spec):
            raise UserError("--device: with --scheduler give one device (each worker uses one), "
                            f"not '{device_spec}'")
        return DaskPool(scheduler, device_spec)
    if is_device_list(device_spec):
        return DevicePool(open_devices(device_spec))
    return None


def open_device_or_pool(device=None, scheduler: Optional[str] = None):
    """(device, pool) for the Python API (fpi_cl.solve, fpi_cl.render): a Device of this
    process is used as given (with a scheduler it is refused: each worker opens its own);
    a --device spec naming several devices, or a scheduler, opens a pool, returned as both;
    any other spec opens its one device, and pool is None."""
    from fpi_cl.device.opencl import Device, open_device
    if isinstance(device, Device):
        if scheduler is not None:
            raise UserError("scheduler: each worker opens its own device; give device as a spec "
                            "(e.g. '0' or 'cpu'), not a Device of this process")
        return device, None
    pool = open_pool(device, scheduler)
    return (pool, pool) if pool is not None else (open_device(device), None)
