"""Run a campaign on Dask distributed: a ``LocalCluster`` by default, or any ``Client``.

The client process submits every pending task (:func:`jaxcab.campaign.worker.run_task`, or
``task_fn``), takes results as they complete (``as_completed``) and writes each one to the
store at once, so a campaign killed at any point keeps every finished task and a rerun does
only the rest. A task that raises is recorded with its traceback and the campaign goes on. A
task whose worker process dies (out of memory, a crash: the nanny restarts the worker) is
rescheduled up to ``max_retries`` times by the scheduler (``allowed-failures``, set for the
cluster this module creates), then recorded as failed (``KilledWorker``).

Ctrl-C: the pending futures are cancelled, the cluster this module made is closed, the
summary is printed and ``KeyboardInterrupt`` is raised again; what was written stays.

Never stuck: the client waits for results in slices of ``poll_s`` seconds and checks that
the scheduler still has a worker; with none for ``no_worker_timeout_s`` seconds (every worker
process killed, a cluster that lost its jobs) the run stops with :class:`CampaignStalled`
naming the tasks left; a rerun resumes. One run per store: the store's lock
(:func:`~jaxcab.campaign.store.lock_store`) is held for the whole run. Result files that are
unreadable (truncated, corrupted) are rerun and named in the summary (``bad_results``).

On a Slurm cluster: build ``dask_jobqueue.SLURMCluster(...)``, ``Client(cluster)``, and pass
``client=``; each worker then needs ``JAX``/``XLA`` thread settings matching its cores.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path

from jaxcab.campaign.spec import CampaignSpec, Task, load_spec
from jaxcab.campaign.store import Store, lock_store
from jaxcab.campaign.worker import format_exception, run_task


@dataclasses.dataclass
class RunSummary:
    """What a :func:`run_campaign` call did: ``submitted``, ``done``, ``failed`` (this run),
    ``skipped`` (already finished), ``interrupted``, ``wall_s``, ``task_s`` (worker-side time
    of each finished task), ``errors`` ({id: one-line error}) and the store's ``status``."""

    submitted: int = 0
    done: int = 0
    failed: int = 0
    skipped: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    task_s: list[float] = dataclasses.field(default_factory=list)
    errors: dict[str, str] = dataclasses.field(default_factory=dict)
    status: dict[str, int] = dataclasses.field(default_factory=dict)
    bad_results: list[str] = dataclasses.field(default_factory=list)

    def text(self) -> str:
        import numpy as np

        lines = [f"campaign: {self.done} done, {self.failed} failed, {self.skipped} already "
                 f"finished, of {self.submitted + self.skipped} tasks; wall {self.wall_s:.1f} s"
                 + (" (interrupted)" if self.interrupted else "")]
        if self.task_s:
            t = np.asarray(self.task_s)
            lines.append(f"task time: median {np.median(t):.1f} s, max {t.max():.1f} s")
        for name in self.bad_results:
            lines.append(f"  UNREADABLE result {name}: rerun")
        if self.status:
            s = self.status
            lines.append(f"store: {s['done']}/{s['total']} done, {s['failed']} failed, "
                         f"{s['pending']} pending")
        for tid, err in list(self.errors.items())[:20]:
            lines.append(f"  FAILED {tid}: {err[:200]}")
        if len(self.errors) > 20:
            lines.append(f"  ... and {len(self.errors) - 20} more (see failures/)")
        return "\n".join(lines)


def worker_env(threads: int) -> dict[str, str]:
    """Environment for a worker process: XLA and BLAS limited to ``threads`` threads."""
    t = str(int(threads))
    return {
        "XLA_FLAGS": f"--xla_cpu_multi_thread_eigen={'true' if threads > 1 else 'false'} "
                     f"intra_op_parallelism_threads={t}",
        "OMP_NUM_THREADS": t, "OPENBLAS_NUM_THREADS": t, "MKL_NUM_THREADS": t,
        "JAX_ENABLE_X64": "1",
    }


@contextlib.contextmanager
def _local_client(n_workers: int, threads_per_worker: int, max_retries: int,
                  memory_limit: str | None):
    import dask
    from dask.distributed import Client, LocalCluster

    # worker-saturation 1: a worker holds only the tasks it runs, so a worker that dies
    # charges its retry budget to the task that killed it, not to queued bystanders
    with dask.config.set({"distributed.scheduler.allowed-failures": int(max_retries),
                          "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.daemon": False}):
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker,
                               processes=True, dashboard_address=None,
                               memory_limit=memory_limit or "auto",
                               env=worker_env(threads_per_worker))
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
            cluster.close()


def run_campaign(
    spec: CampaignSpec | str | Path,
    out: str | Path,
    *,
    client=None,
    n_workers: int = 1,
    threads_per_worker: int = 1,
    memory_limit: str | None = None,
    task_fn: Callable[[dict], dict] = run_task,
    only: set[str] | None = None,
    retry_failed: bool = True,
    progress: bool = True,
    on_result: Callable[[Task, dict | None, str | None], None] | None = None,
    poll_s: float = 2.0,
    no_worker_timeout_s: float = 120.0,
) -> RunSummary:
    """Run the pending tasks of ``spec`` (a :class:`CampaignSpec` or a TOML path) into the
    store ``out`` (created or resumed) and return a :class:`RunSummary`.

    ``client``: a ``dask.distributed.Client`` to use (left open); default a ``LocalCluster``
    of ``n_workers`` processes x ``threads_per_worker`` threads (closed at the end).
    ``task_fn``: the task function (default :func:`~jaxcab.campaign.worker.run_task`).
    ``only``: run only these ids. ``retry_failed``: rerun tasks with a failure record (else
    leave them). ``on_result(task, result | None, error | None)``: called in the client after
    each task is stored. The retry budget for lost workers is the largest ``max_retries`` of
    the spec's fit options. ``poll_s``, ``no_worker_timeout_s`` (s): the liveness check (see
    the module docstring). Raises :class:`~jaxcab.campaign.store.StoreLocked` if another run
    holds the store, :class:`CampaignStalled` if no worker is left.
    """
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    if n_workers < 1 or threads_per_worker < 1:
        raise ValueError(f"n_workers and threads_per_worker must be >= 1, got {n_workers}, "
                         f"{threads_per_worker}")
    if not (poll_s > 0 and no_worker_timeout_s > 0):
        raise ValueError(f"poll_s and no_worker_timeout_s must be > 0, got {poll_s}, "
                         f"{no_worker_timeout_s}")
    Path(out).mkdir(parents=True, exist_ok=True)
    with lock_store(out):
        store = Store.create(out, spec)
        ids = {t.id for t in spec.tasks} if only is None else set(only)
        failed_before = store.failed_ids()
        todo = [t for t in store.pending(ids) if retry_failed or t.id not in failed_before]
        summary = RunSummary(skipped=len(ids) - len(todo),
                             bad_results=[p.name for p in store.bad_results()])
        t0 = time.perf_counter()
        if not todo:
            summary.status = store.status({t.id for t in spec.tasks})
            if progress:
                print(summary.text(), flush=True)
            return summary
        retries = max(int(t.fit.get("max_retries", 1)) for t in todo)
        ctx = (contextlib.nullcontext(client) if client is not None
               else _local_client(n_workers, threads_per_worker, retries, memory_limit))
        try:
            with ctx as cl:
                _run(cl, store, todo, task_fn, summary, progress, on_result,
                     poll_s, no_worker_timeout_s)
        except KeyboardInterrupt:
            summary.interrupted = True
            raise
        finally:
            summary.wall_s = time.perf_counter() - t0
            summary.status = store.status({t.id for t in spec.tasks})
            if progress:
                print(summary.text(), flush=True)
    return summary


class CampaignStalled(RuntimeError):
    """No Dask worker was alive for ``no_worker_timeout_s``: the run cannot progress."""


def _n_workers(client) -> int | None:
    try:
        return len(client.scheduler_info(n_workers=-1)["workers"])
    except TypeError:  # older distributed: no n_workers argument
        return len(client.scheduler_info()["workers"])
    except Exception:  # noqa: BLE001 (a scheduler that cannot answer counts as unknown)
        return None


def _run(client, store: Store, todo: list[Task], task_fn, summary: RunSummary, progress,
         on_result, poll_s: float, no_worker_timeout_s: float) -> None:
    from dask.distributed import wait
    from tqdm.auto import tqdm

    run_tag = uuid.uuid4().hex[:6]
    futures = {}
    for t in todo:
        f = client.submit(task_fn, t.to_dict(), key=f"{t.id}-{run_tag}", pure=False)
        futures[f.key] = (f, t)
    summary.submitted = len(todo)
    bar = tqdm(total=len(todo), unit="task", desc=store.name, disable=not progress,
               dynamic_ncols=True)
    def completed():
        """Futures as they finish; CampaignStalled when no worker is left."""
        pending = {f for f, _ in futures.values()}
        alone_since = None
        while pending:
            try:
                done, pending = wait(pending, timeout=poll_s, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            yield from done
            if done:
                alone_since = None
                continue
            if _n_workers(client) == 0:
                alone_since = alone_since or time.monotonic()
                if time.monotonic() - alone_since > no_worker_timeout_s:
                    left = sorted(futures[f.key][1].id for f in pending)
                    raise CampaignStalled(
                        f"no Dask worker alive for {no_worker_timeout_s:g} s with "
                        f"{len(left)} task(s) left ({', '.join(left[:5])}"
                        f"{', ...' if len(left) > 5 else ''}); finished tasks are stored, "
                        f"rerun to resume")
            else:
                alone_since = None

    try:
        for fut in completed():
            task = futures.pop(fut.key)[1]
            result, error = None, None
            if fut.status == "finished":
                result = fut.result()
                store.write_result(task.id, result)
                summary.done += 1
                tt = result.get("timings", {}).get("total_s") if isinstance(result, dict) \
                    else None
                if tt is not None:
                    summary.task_s.append(float(tt))
            else:
                error, text = _error_of(fut)
                store.write_failure(task.id, error, text)
                summary.failed += 1
                summary.errors[task.id] = error
            fut.release()
            bar.update(1)
            bar.set_postfix(done=summary.done, failed=summary.failed)
            if on_result is not None:
                on_result(task, result, error)
    except BaseException:
        for f, _ in futures.values():
            f.cancel()
        raise
    finally:
        bar.close()


def _error_of(fut) -> tuple[str, str]:
    """(one-line error, traceback text) of a future that did not finish."""
    try:
        exc = fut.exception()
    except BaseException as err:  # noqa: BLE001 (a cancelled future raises its reason)
        exc = err
    if exc is None:
        return f"task ended with status {fut.status!r}", ""
    try:
        tb = fut.traceback()
    except BaseException:  # noqa: BLE001
        tb = None
    return format_exception(exc, tb)


def default_threads() -> int:
    """Cores visible to this process (for the CLI's default worker count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
