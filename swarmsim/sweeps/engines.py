"""Executors of a sweep: this process, a local process pool, or a Dask cluster."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import queue
import re
import select
import signal
import threading
import time
from collections.abc import Iterable, Iterator, Sequence


class Completions:
    """Futures of any kind (concurrent.futures or distributed), yielded as they finish.

    ``add(future)`` may be called while iterating; :meth:`next` waits at most ``poll``
    seconds at a time, so Ctrl-C is handled promptly.
    """

    def __init__(self, poll: float = 0.2):
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._pending: set = set()
        self.poll = poll

    def add(self, future) -> None:
        self._pending.add(future)
        future.add_done_callback(self._done.put)

    def __len__(self) -> int:
        return len(self._pending)

    def next(self):
        while True:
            try:
                fut = self._done.get(timeout=self.poll)
            except queue.Empty:
                continue
            if fut in self._pending:
                self._pending.discard(fut)
                return fut

    def __iter__(self) -> Iterator:
        while self._pending:
            yield self.next()

    def pending(self) -> list:
        return list(self._pending)


class SerialEngine:
    """Runs each trial in this process when submitted (``--workers 0``): for debugging."""

    capacity = 1
    window = 1
    name = "this process"

    def submit(self, fn, *args) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001
            fut.set_exception(exc)
        return fut

    def is_pool_crash(self, exc: BaseException) -> bool:
        return False

    def cancel(self, futures: Iterable) -> None:
        pass

    def close(self, abort: bool = False) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


def _worker_init(parent_pid: int | None = None) -> None:
    # Ctrl-C goes to the whole process group; only the parent should react to it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid:
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True,
                         name="swarmsim-parent-watch").start()


def _exit_with_parent(pid: int) -> None:
    """Exit this worker when the sweep's process dies (SIGKILL leaves no one to stop us)."""
    try:
        fd = os.pidfd_open(pid)  # Linux >= 5.3: readable once the process has exited
        select.select([fd], [], [])
    except (AttributeError, OSError):
        while True:
            time.sleep(1.0)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                pass
    os._exit(1)


@contextlib.contextmanager
def _signals_deferred():
    """Hold Ctrl-C and SIGTERM back while worker processes may be started, then act on them.

    Ctrl-C reaches the whole process group. A worker (and the forkserver, which imports the
    preload modules first) would otherwise take it before ``_worker_init`` ignores it, and print
    its own KeyboardInterrupt traceback: SIGINT is blocked in this thread here, and processes
    started here inherit that mask, so they never see it. SIGTERM stays unblocked (``abort``
    terminates workers with it). A signal that arrives meanwhile (in this thread, or in another
    thread that has it unblocked) is held until the processes have started and are registered in
    the pool, so an abort finds and stops every one of them, and is then raised as usual.
    """
    held: list[int] = []
    handlers = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, lambda signum, frame: held.append(signum))
    except ValueError:  # not the main thread: Python runs no handler here anyway
        pass
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if hasattr(signal, "pthread_sigmask") else None
    try:
        yield
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending SIGINT runs its handler now
        for sig in dict.fromkeys(held):
            handler = handlers.get(sig)
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(sig)


def _start_forkserver_ignoring_ctrl_c() -> None:
    """Start multiprocessing's forkserver with SIGINT ignored, the one disposition a process
    keeps across exec (it unblocks a blocked mask): a Ctrl-C to the process group while the
    forkserver imports its preload modules (seconds) then reaches neither it nor the workers it
    forks, which would each print a KeyboardInterrupt traceback. Called inside
    ``_signals_deferred``: a Ctrl-C pending here (blocked) would be discarded by ignoring it, so
    it is raised again once the handler is back, and the deferral delivers it as usual."""
    from multiprocessing import forkserver

    if threading.current_thread() is not threading.main_thread():
        forkserver.ensure_running()
        return
    pending = signal.SIGINT in signal.sigpending() if hasattr(signal, "sigpending") else False
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()  # a no-op once it runs
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending:
            signal.raise_signal(signal.SIGINT)


def default_workers() -> int:
    """CPUs this process may run on (``os.sched_getaffinity``), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def default_start_method() -> str:
    """``forkserver`` where available (fork-safe with threads in the parent), else ``spawn``."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class ProcessPoolEngine:
    """A ``concurrent.futures.ProcessPoolExecutor`` that is rebuilt when a worker dies.

    start_method: "forkserver" (default on Linux), "spawn" or "fork". The parent has
    threads (progress bar, the pool's own manager thread), so plain fork risks deadlocks.
    preload: modules the forkserver imports once, so each worker starts with them loaded.
    """

    name = "process pool"

    def __init__(self, workers: int | None = None, start_method: str | None = None,
                 preload: Sequence[str] = ()):
        self.workers = workers or default_workers()
        self.capacity = self.workers
        self.start_method = start_method or default_start_method()
        self._ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver" and preload:
            self._ctx.set_forkserver_preload(list(preload))
        self._pool: cf.ProcessPoolExecutor | None = None
        self.restarts = 0

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        if self.start_method == "forkserver":
            _start_forkserver_ignoring_ctrl_c()
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                      initializer=_worker_init, initargs=(os.getpid(),))

    def submit(self, fn, *args) -> cf.Future:
        with _signals_deferred():  # processes started here never see Ctrl-C (see there)
            if self._pool is None:
                self._pool = self._new_pool()
            try:
                return self._pool.submit(fn, *args)
            except cf.process.BrokenProcessPool:
                self._discard_pool()
                self.restarts += 1
                self._pool = self._new_pool()
                return self._pool.submit(fn, *args)

    def is_pool_crash(self, exc: BaseException) -> bool:
        return isinstance(exc, cf.process.BrokenProcessPool)

    def cancel(self, futures: Iterable) -> None:
        for f in futures:
            f.cancel()

    def _discard_pool(self, abort: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if abort:
            # Running trials would otherwise finish first (minutes); stop them now.
            for proc in list(getattr(pool, "_processes", {}).values()):
                try:
                    proc.terminate()
                except Exception:  # noqa: BLE001 - already gone
                    pass
        pool.shutdown(wait=True, cancel_futures=True)

    def close(self, abort: bool = False) -> None:
        self._discard_pool(abort=abort)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


_CLUSTER_RE = re.compile(r"^tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):(\d{1,5})$")


def check_cluster_address(address: str) -> str:
    """Return ``address`` if it reads ``tcp://HOST:PORT`` (port 1-65535), else raise ValueError."""
    m = _CLUSTER_RE.match(address)
    if not m or not 1 <= int(m.group(2)) <= 65535:
        raise ValueError(f"{address!r} is not an address of the form tcp://HOST:PORT (port 1-65535)")
    return address


def _client_class(Client):
    """Dask's Client, less the clean-up of one that never connected: a server that answers but
    speaks no Dask left a half-built Client whose ``__del__`` waited 20 s to close it and then
    printed a traceback ("Exception ignored in ... TimeoutError") after the one-line error."""

    class ConnectedClient(Client):
        _connected = False

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._connected = True

        def __del__(self):
            if self._connected:
                super().__del__()

    return ConnectedClient


class DaskEngine:
    """Trials on a Dask ``distributed`` cluster; workers need swarmsim (and the trial module)."""

    name = "Dask cluster"

    def __init__(self, address: str | None = None, client=None, timeout: float = 10.0):
        import logging

        from distributed import Client

        # A lost scheduler is reported by the sweep in one line (lost()); the client would log its
        # reconnection failure with a traceback first.
        logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
        if client is None:
            check_cluster_address(address)
            self._client, self._owned = _client_class(Client)(address, timeout=timeout, set_as_default=False), True
        else:
            self._client, self._owned = client, False
        self.address = address or client.scheduler.address
        nthreads = self._client.nthreads()
        self.capacity = max(1, sum(nthreads.values()))

    def submit(self, fn, *args):
        return self._client.submit(fn, *args, pure=False)

    def is_pool_crash(self, exc: BaseException) -> bool:
        return False

    def lost(self) -> str | None:
        """Why the cluster is gone (one line), or None while its scheduler answers: the client
        may still say "running" while it tries to reconnect, so the scheduler's port is asked."""
        import socket
        from urllib.parse import urlsplit

        if self._client.status not in ("running", "connecting"):
            return f"lost the Dask scheduler at {self.address} (client {self._client.status})"
        where = urlsplit(self.address)
        try:
            with socket.create_connection((where.hostname, where.port), timeout=2.0):
                return None
        except (OSError, ValueError, TypeError) as exc:
            return f"lost the Dask scheduler at {self.address} ({getattr(exc, 'strerror', None) or exc})"

    def cancel(self, futures: Iterable) -> None:
        futures = list(futures)
        if futures:
            try:
                self._client.cancel(futures)
            except Exception:  # noqa: BLE001 - the cluster may be gone already
                pass

    def close(self, abort: bool = False) -> None:
        if self._owned:
            try:
                self._client.close(timeout=5)
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


def make_engine(workers: int | None = None, cluster: str | None = None, **kwargs):
    """The executor for ``--workers N`` (0: this process) or ``--cluster tcp://HOST:PORT``."""
    if cluster:
        return DaskEngine(cluster, **kwargs)
    if workers == 0:
        return SerialEngine()
    return ProcessPoolEngine(workers, **kwargs)


def _is_cancellation(exc: BaseException) -> bool:
    import asyncio

    return isinstance(exc, (cf.CancelledError, asyncio.CancelledError)) or type(exc).__name__ in (
        "FutureCancelledError", "CancelledError")

