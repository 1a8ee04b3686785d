"""The sweep's trials as Ray tasks: a local Ray of ``workers`` CPUs by default, or an existing cluster.

Each trial is one task of one CPU (``engine.call_trial``, which catches the trial's own failure); at
most ``workers`` run at once, and outcomes are yielded as they finish. A task that Ray itself loses (a
worker process that died) becomes a failed outcome with Ray's reason. Ray is the ``cluster`` extra.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

from vtloc.frontends.core.errors import ConfigError
from vtloc.fusion.sweep.trial import call_trial

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install -e \".[cluster]\" (Ray, pinned in pyproject.toml)"
# results are small JSON trees: the object store needs little of the machine's shared memory
OBJECT_STORE_BYTES = 128 * 2**20


def import_ray():
    """The ``ray`` module, or a ConfigError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--workers and --ray run trials on Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def ray_outcomes(trials, workers: int, address: str | None) -> Iterator[dict]:
    """``engine.call_trial``'s dicts for ``trials``, run as Ray tasks, in the order they finish."""
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        common = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
        if address:
            ray.init(address=address, **common)
        else:   # "local": our own instance, never one that another program on this machine started
            ray.init(address="local", num_cpus=workers, object_store_memory=OBJECT_STORE_BYTES, **common)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(call_trial)
        limit = workers if workers > 1 or not address else max(1, int(ray.cluster_resources().get("CPU", 1)))
        queue, pending = list(trials), {}
        while queue or pending:
            while queue and len(pending) < limit:
                t = queue.pop(0)
                pending[remote.remote(t.fn, t.kwargs, t.key, t.seed)] = t
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                t = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                    yield {"key": t.key, "seed": t.seed, "ok": False, "result": None,
                           "cause": f"{type(exc).__name__}: {reason}", "wall_s": 0.0, "cpu_s": 0.0}
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
