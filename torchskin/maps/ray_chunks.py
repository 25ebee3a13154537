"""The chunks of a per-pixel fit as Ray tasks (``pip install torchskin[distributed]``).

The driver computes each chunk's curves and sends them, a few chunks ahead of the workers; a worker only fits
(:class:`~torchskin.maps.fit.ChunkFit`, the code the local backend runs, with as many threads), and
the driver places each result as it arrives. Ray is started and joined as the sweeps do
(:mod:`torchskin.sweep.ray_backend`).
"""
from __future__ import annotations

from ..sweep.ray_backend import ray_session


def _fit_remote(worker, angles, radiance, usable):
    return worker(angles, radiance, usable)


def fit_on_ray(worker, chunks: list, curves_of, bar, address: str | None = None, workers: int | None = None) -> list:
    """Fit ``chunks`` (pixel indices) as tasks; ``curves_of(chunk)`` gives a task's arguments; returns
    the chunks' results in order. A local instance of ``workers`` CPUs unless ``address`` names a
    cluster (or Ray is already running); a local instance is shut down at the end, Ctrl-C included."""
    with ray_session(address, workers) as (ray, pending):
        task = ray.remote(num_cpus=worker.threads)(_fit_remote)
        shared = ray.put(worker)
        # two chunks in flight per CPU: the workers never wait, and the curves sent stay a few chunks' worth
        window = max(2, 2 * int(ray.cluster_resources().get("CPU", 1) // worker.threads))
        todo = list(enumerate(chunks))[::-1]
        results: list = [None] * len(chunks)
        while todo or pending:
            while todo and len(pending) < window:
                i, chunk = todo.pop()
                pending[task.remote(shared, *curves_of(chunk))] = (i, chunk.numel())
            # a timeout: the main thread comes back to Python, where a SIGTERM's handler runs
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            if ready:
                i, size = pending.pop(ready[0])
                results[i] = ray.get(ready[0])
                bar.update(size)
        return results
