"""Evaluation episodes on Ray (the optional extra ``ms-graspcorrect[ray]``): from two cores to a cluster.

:func:`run_on_ray` runs the jobs of :func:`~ms_graspcorrect.evaluation.correction.evaluate` on Ray
actors. Each actor is one worker process holding an
:class:`~ms_graspcorrect.evaluation.correction.EpisodeRunner` (its own ManiSkill env, hooks and
policies) for as long as the run lasts. The scheduling is by *cell*, one (task, policy,
condition, seed set): an idle worker takes the next episode of its cell, or the next cell when
its own is done, so it keeps its env and warm renderer across a cell's episodes and moves to
another task only between cells; when no cell is left, it takes half of the episodes left in the
largest cell another worker holds, so that no worker idles while another has a queue. Each
episode is one actor call, and its row comes back to the driver as soon as it is done. The driver alone writes ``episodes.jsonl``, so resume works exactly
as in the serial path.

If a worker dies (killed, out of memory, its node lost: ``RayActorError`` or
``OutOfMemoryError``), Ray restarts the actor (``max_restarts=-1``: a new process, which builds
its env again on its next call) and does not retry the call itself (``max_task_retries=0``). The
driver resubmits the lost episode, at most ``attempts`` times in all (calls refused while the
actor restarts are asked again every second, up to ``restart_wait_s`` times). Only the episode in
flight is lost, and it has no row yet, so nothing is duplicated. An error raised *inside* an episode (a bug, a bad checkpoint) is not retried: it
stops the run, as it would in the serial path.

``address=None`` starts a local Ray in this process, with ``workers`` CPUs (default: all of this
machine's). An address (``ray start --head`` prints it) joins an existing cluster, whose nodes must
have the package and its assets installed (``scripts/setup.sh``).
"""

from __future__ import annotations

import time
from collections import deque
from typing import Callable

from tqdm import tqdm


class _Worker:
    """The body of a Ray actor: one :class:`EpisodeRunner`, built on the first call."""

    def __init__(self, settings: dict):
        self.settings, self.runner = settings, None

    def run(self, job: tuple) -> dict:
        from ms_graspcorrect.evaluation.correction import EpisodeRunner

        if self.runner is None:
            self.runner = EpisodeRunner(**self.settings)
        return self.runner.run(job)


def cells(todo: list[tuple]) -> deque:
    """The jobs grouped by (task, policy, condition, seed set), in their first job's order."""
    out: dict[tuple, list] = {}
    for job in todo:
        out.setdefault(job[:4], []).append(job)
    return deque(deque(jobs) for jobs in out.values())


def start_ray(address: str | None = None, workers: int | None = None) -> int:
    """Join the cluster at ``address``, or start a local Ray with ``workers`` CPUs, unless this
    process already has one; returns the CPUs it offers."""
    try:
        import ray
    except ImportError as e:
        raise ImportError("--ray needs the Ray extra: pip install 'ms-graspcorrect[ray]'") from e
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    return int(ray.cluster_resources().get("CPU", 1))


def run_on_ray(todo: list[tuple], settings: dict, write: Callable[[tuple, dict], None], address: str | None = None,
               workers: int | None = None, attempts: int = 3, restart_wait_s: int = 120, progress: bool = True) -> None:
    """Run ``todo`` on Ray workers built with ``settings`` (:class:`EpisodeRunner`'s arguments),
    calling ``write(job, row)`` in this process as each row arrives (see the module docstring)."""
    if not todo:
        return
    import ray

    cpus = start_ray(address, workers)
    n = max(1, min(workers or cpus, cpus, len(todo)))
    # Older Rays have no ActorUnavailableError; an actor killed for memory raises OutOfMemoryError.
    unavailable = getattr(ray.exceptions, "ActorUnavailableError", ())
    lost = (ray.exceptions.RayActorError, getattr(ray.exceptions, "OutOfMemoryError", ray.exceptions.RayActorError))
    actor_class = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(_Worker)
    actors = [actor_class.remote(settings) for _ in range(n)]
    queue, own = cells(todo), {k: deque() for k in range(n)}
    tries: dict[tuple, int] = {}
    waits: dict[tuple, int] = {}
    pending: dict = {}

    def submit(k: int) -> None:
        if not own[k] and queue:
            own[k] = queue.popleft()
        if not own[k]:  # no cell left: take the second half of the largest one another worker holds
            j = max(own, key=lambda i: len(own[i]))
            for _ in range(len(own[j]) // 2):
                own[k].appendleft(own[j].pop())
        if own[k]:
            job = own[k].popleft()
            tries[job] = tries.get(job, 0) + 1
            pending[actors[k].run.remote(job)] = (k, job)

    for k in range(n):
        submit(k)
    bar = tqdm(total=len(todo), desc=f"episodes on {n} Ray workers", disable=not progress)
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            k, job = pending.pop(ref)
            try:
                row = ray.get(ref)
            except unavailable as e:  # still restarting: ask again shortly
                waits[job] = waits.get(job, 0) + 1
                if waits[job] > restart_wait_s:
                    raise RuntimeError(f"the worker for episode {job} did not come back in {restart_wait_s} s") from e
                tries[job] -= 1
                time.sleep(1.0)
                own[k].appendleft(job)
            except lost as e:  # the worker died: Ray restarts it, we resubmit
                if tries[job] >= attempts:
                    raise RuntimeError(f"episode {job} lost its worker {attempts} times; giving up") from e
                own[k].appendleft(job)
            except ray.exceptions.RayTaskError as e:  # the episode itself raised: as in the serial path
                raise e.as_instanceof_cause() from None
            else:
                write(job, row)
                bar.update()
            submit(k)
    finally:
        bar.close()
        for a in actors:
            try:
                ray.kill(a)
            except Exception:  # noqa: BLE001 - already gone; the others must still go
                pass

