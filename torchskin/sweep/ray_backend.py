"""The same trials as tasks on a Ray cluster (``pip install torchskin[distributed]``).

Workers only compute (``run_trial``); the driver writes each result atomically as it
arrives, so the output folder need not be shared with the workers, and Ray does the
scheduling (one CPU per trial by default, ``ray.num_cpus_per_trial`` in the config).
"""
from __future__ import annotations

import contextlib
import logging
import signal
import socket
import threading
import time

from .grid import Trial
from .store import save_result
from .trials import run_trial

# seconds to wait for a cluster's address to accept a connection before giving up
CONNECT_TIMEOUT = 10.0


def _remote_trial(kind: str, config: dict) -> tuple[dict, float]:
    t = time.perf_counter()
    metrics = run_trial(kind, config)
    return metrics, time.perf_counter() - t


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None):
    """Ray for one run: ``(ray, pending)``, where the caller keeps its submitted tasks in ``pending``
    (a dict keyed by object ref). A local instance of ``num_cpus`` CPUs is started unless
    ``address`` names a cluster or Ray is already running, and shut down at the end. On Ctrl-C a
    cluster's pending tasks are cancelled (they would outlive this driver; a local instance goes
    down whole at shutdown, and cancelling there can trip Ray's core on a task that just finished)."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError("backend 'ray' needs Ray: pip install 'torchskin[distributed]'") from exc
    started = not ray.is_initialized()
    if started:
        init_keeping_sigterm(ray, address, num_cpus)
    pending: dict = {}
    try:
        yield ray, pending
    except KeyboardInterrupt:
        if not started:
            for ref in pending:
                ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def run_on_ray(cfg, todo: list[Trial], bar, address: str | None = None, num_cpus: int | None = None) -> None:
    with ray_session(address, num_cpus) as (ray, pending):
        task = ray.remote(num_cpus=float(cfg.ray.get("num_cpus_per_trial", 1)))(_remote_trial)
        pending.update({task.remote(cfg.trial, t.config): t for t in todo})
        while pending:
            # a timeout: the main thread comes back to Python, where a SIGTERM's handler runs
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            if not ready:
                continue
            trial = pending.pop(ready[0])
            metrics, seconds = ray.get(ready[0])
            save_result(cfg.out, trial, metrics, seconds)
            bar.set_postfix_str(trial.id[:40])
            bar.update(1)


def check_reachable(address: str | None, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse, within ``timeout`` seconds, a cluster ``address`` (``host:port`` or
    ``ray://host:port``) where nothing accepts a connection: Ray's own connect retries for minutes.
    ``None`` (a new local instance) and ``"auto"``/``"local"`` (found by Ray on this machine) pass.

    Raises:
        ConnectionError: naming the address and why it cannot be reached.
    """
    if address is None or address in ("auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ConnectionError(f"ray address {address!r}: expected host:port, ray://host:port or 'auto'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConnectionError(f"ray address {address}: no Ray cluster reachable within {timeout:g} s "
                              f"({exc.strerror or exc}); start one with 'ray start --head', or leave "
                              "--ray-address out for a local instance") from None


def init_keeping_sigterm(ray, address: str | None, num_cpus: int | None) -> None:
    """``ray.init``, then this process's SIGTERM handler again: Ray's core installs its own, which
    dumps a C++ stack and kills the process instead of letting the sweep stop cleanly."""
    main = threading.current_thread() is threading.main_thread()
    handler = signal.getsignal(signal.SIGTERM) if main else None
    # address None starts a local instance; "auto" or "ray://host:10001" joins a cluster
    ray.init(address=address, num_cpus=num_cpus if address is None else None, include_dashboard=False,
             log_to_driver=False, logging_level=logging.WARNING)
    if main and handler is not None:
        signal.signal(signal.SIGTERM, handler)
