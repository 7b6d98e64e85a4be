"""Where the grid's runs go: a pool of local worker processes, or one Ray task per run.

Each executor yields (spec, result) per run as it finishes, a result being what
:func:`run.run_one` returns; the driver alone writes the CSV. A run whose first stage is another run of
the grid (``after``) starts once that one has finished. Ray is optional and
imported only by :func:`ray_results`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import torch

from . import ExperimentError
from .run import run_one


def _worker_init(threads: int = 1) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    torch.set_num_threads(threads)


def released(held: list[dict], unfinished: set) -> list[dict]:
    """The held runs whose first stage (``after``, grid.with_first_stages) is not among the `unfinished`
    run folders, taken out of `held`: they may start now."""
    free = [sp for sp in held if sp.get("after") not in unfinished]
    held[:] = [sp for sp in held if sp.get("after") in unfinished]
    return free


def local_results(specs: list[dict], workers: int, threads: int | None = None):
    """(spec, result) per run as it finishes, from a pool of local worker processes, each with `threads` torch
    threads (default: the cores divided among the workers that run)."""
    n = threads or max(1, (os.cpu_count() or 1) // max(1, min(workers, len(specs))))
    # The pool's workers are the child processes started from here on: on an interrupt they are
    # ended at once, rather than left to finish the run they are on.
    before = set(mp.active_children())
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(specs)),
        mp_context=mp.get_context("spawn"),
        initializer=_worker_init,
        initargs=(n,),
    )
    try:
        unfinished, held = {sp["dir"] for sp in specs}, list(specs)
        pending = {pool.submit(run_one, sp): sp for sp in released(held, unfinished)}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                sp = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception:  # noqa: BLE001 - e.g. a worker killed by the OS (BrokenProcessPool)
                    res = {"error": traceback.format_exc()}
                unfinished.discard(sp["dir"])
                yield sp, res
            pending.update({pool.submit(run_one, sp): sp for sp in released(held, unfinished)})
    except BaseException:
        # Stop at once (Ctrl-C): drop the queued runs and end the workers (their last finished epoch is checkpointed).
        procs = [p for p in mp.active_children() if p not in before]
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _run_one_in_ray(spec: dict) -> dict:
    """A Ray task: one run, one torch thread per CPU the task holds."""
    import ray

    cpus = max(1, int(round(ray.get_runtime_context().get_assigned_resources().get("CPU", 1))))
    os.environ["OMP_NUM_THREADS"] = str(cpus)
    torch.set_num_threads(cpus)
    return run_one(spec)


def ray_results(
    specs: list[dict],
    workers: int,
    address: str | None = None,
    cpus_per_task: float = 1.0,
    gpus_per_task: float = 0.0,
    num_cpus: int | None = None,
    object_store_memory: int | None = None,
):
    """(spec, result) per run as it finishes, each run a Ray task on the cluster at `address`
    (None: a local Ray with `num_cpus`, default `workers`, and `object_store_memory` bytes, default Ray's).
    A task that fails is reported, and the grid goes on. Runs pass only small dicts, so the object store
    can be small."""
    try:
        import ray  # optional: the ray extra
    except ImportError:
        raise ExperimentError("--executor ray needs Ray: pip install -e '.[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(
                num_cpus=num_cpus or workers,
                object_store_memory=object_store_memory,
                log_to_driver=False,
                include_dashboard=False,
            )
    task = ray.remote(num_cpus=cpus_per_task, num_gpus=gpus_per_task, max_retries=0)(_run_one_in_ray)
    unfinished, held = {sp["dir"] for sp in specs}, list(specs)
    pending = {task.remote(sp): sp for sp in released(held, unfinished)}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            sp = pending.pop(ready[0])
            try:
                res = ray.get(ready[0])
            except Exception:  # noqa: BLE001 - a worker that died, a task the cluster could not run
                res = {"error": traceback.format_exc()}
            unfinished.discard(sp["dir"])
            yield sp, res
            pending.update({task.remote(sp): sp for sp in released(held, unfinished)})
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
