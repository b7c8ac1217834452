"""The sweep on Ray: each :class:`~gailjax.sweep.tasks.GroupTask` is one Ray task.

``run_grid(..., engine="ray")`` (CLI: ``gailjax sweep --engine ray [--address ADDR]``) gives the
driver's tasks to Ray and writes the store itself, one row per run as each task returns
(``ray.wait``), exactly as the local engine does. Ray is an optional extra
(``pip install "gailjax[ray]"``), imported only here and only when this engine runs.

- Where: without an address, a local Ray instance of ``workers`` CPUs, started for the sweep and
  shut down after it (Ray ties the processes it starts to the driver's life, ``kill -9``
  included). With one (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:10001"``) the sweep joins that
  cluster and uses all its CPUs. A process that already called ``ray.init`` keeps its Ray: the
  sweep runs on it and leaves it running.
- A task: ``num_cpus=1`` (Ray's accounting: XLA's CPU runtime may still use every core of
  the node, as the local engine's workers would unpinned), the local workers' ``XLA_FLAGS``
  through the task's runtime environment, the persistent compilation cache turned on in the
  worker when the driver uses it: the folder is the node's own (``$GAILJAX_CACHE_DIR`` in the
  environment its ``ray start`` ran in, else ``~/.cache/gailjax/jax-VERSION``), so a node
  compiles each program set once, whichever of its workers runs the task.
- Keeping a program's tasks together: :func:`~gailjax.sweep.tasks.schedule` cuts the tasks
  into one ordered list per CPU of the cluster (tasks that share a compiled program on one
  list), and each list is a chain: the driver submits a list's next task when its previous one
  returns, pinned (softly: Ray may move it if the node is gone) to the list's node. So at most
  one task per list runs at a time, its successors find the list's programs in the node's cache
  (and in the worker's memory when Ray reuses the process, as it does for one function), and a
  failed task does not fail the rest of its list, as a chain of object dependencies would.
  CPUs that join the cluster after the sweep started are not used by it.
- Faults: a task whose worker died (``kill -9``, a lost node) is retried by Ray
  (:data:`MAX_RETRIES` times); rows come back only with a task's result, so a retried task
  reports once, and the driver skips any key it already wrote. A task that raised comes back as
  an error record (:func:`~gailjax.sweep.tasks.attempt_task`); one whose retries ran out, as
  the Ray error; both go to the store's error log and the sweep goes on.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator

from gailjax import cache
from gailjax.errors import GailjaxError
from gailjax.sweep.local import WORKER_XLA_FLAGS
from gailjax.sweep.tasks import GroupTask, attempt_task, error_record, schedule

INSTALL = 'pip install "gailjax[ray]"'
MAX_RETRIES = 3  # re-runs of a task whose worker process died


def import_ray():
    """The ``ray`` module, or a :class:`GailjaxError` that says how to install it."""
    try:
        import ray
    except ImportError as err:
        raise GailjaxError(
            f"engine 'ray': Ray is not installed ({err}); install it with: {INSTALL}"
        ) from None
    return ray


def gailjax_task(task: dict, use_cache: bool) -> dict:
    """One group in a Ray worker: its outcome (``{"rows": ...}`` or ``{"error": ...}``)."""
    if use_cache:
        cache.enable()  # the node's folder (see the module's docstring)
    return attempt_task(task)


def _connect(ray, workers: int, address: str | None) -> bool:
    """Start or join Ray; True when this call started (and so must stop) it."""
    if ray.is_initialized():
        return False
    try:
        with warnings.catch_warnings():
            # Ray starts its processes by fork + exec, which JAX's at-fork warning cannot tell
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            if address is None:
                ray.init(num_cpus=workers, include_dashboard=False)
            else:
                ray.init(address=address)
    except ConnectionError as err:
        raise GailjaxError(
            f"address: cannot join the Ray cluster at {address!r} ({err}); start one with "
            "`ray start --head`, or leave --address out for a local Ray instance"
        ) from None
    return True


def _node_of_each_list(ray, n_lists: int) -> list[str | None]:
    """The node each task list runs on: the alive nodes' CPUs, dealt out in turn (None where
    there is one node: Ray places the tasks itself)."""
    slots = [
        node["NodeID"]
        for node in ray.nodes()
        if node.get("Alive")
        for _ in range(int(node.get("Resources", {}).get("CPU", 0)))
    ]
    if len(set(slots)) <= 1:
        return [None] * n_lists
    # node by node: consecutive lists of schedule() (similar loads) spread over the nodes
    order = sorted(range(len(slots)), key=lambda i: (slots[:i].count(slots[i]), i))
    return [slots[order[i % len(order)]] for i in range(n_lists)]


def outcomes(
    tasks: list[GroupTask], workers: int, address: str | None = None
) -> Iterator[tuple[GroupTask, dict]]:
    """``(task, outcome)`` in the order Ray finishes them (see the module's docstring)."""
    ray = import_ray()
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    if not tasks:  # nothing left to run: no Ray to start
        return
    started = _connect(ray, workers, address)
    try:
        cpus = workers if started and address is None else ray.cluster_resources().get("CPU", 1)
        lists = [list(t) for t in schedule(tasks, max(int(cpus), 1))]
        nodes = _node_of_each_list(ray, len(lists))
        remote = ray.remote(
            num_cpus=1,
            max_retries=MAX_RETRIES,
            runtime_env={"env_vars": {"XLA_FLAGS": os.environ.get("XLA_FLAGS", WORKER_XLA_FLAGS)}},
        )(gailjax_task)
        use_cache = bool(os.environ.get(cache.ENV_DIR)) and not os.environ.get(cache.ENV_OFF)
        pending: dict = {}

        def submit(i: int) -> None:
            task = lists[i].pop(0)
            options = {}
            if nodes[i] is not None:
                options["scheduling_strategy"] = NodeAffinitySchedulingStrategy(nodes[i], soft=True)
            pending[remote.options(**options).remote(task.to_dict(), use_cache)] = (i, task)

        for i in range(len(lists)):
            submit(i)
        while pending:
            [ready], _ = ray.wait(list(pending), num_returns=1)
            i, task = pending.pop(ready)
            try:
                outcome = ray.get(ready)
            except Exception as err:  # retries ran out (its worker or node kept dying)
                outcome = {"error": error_record(task, err)}
            if lists[i]:
                submit(i)  # before the driver writes: the list's worker is not left idle
            yield task, outcome
    finally:
        if started:
            ray.shutdown()
