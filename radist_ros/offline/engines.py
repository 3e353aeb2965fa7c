"""
Where the bags of a multi-bag replay run: this machine's process pool, or a Dask cluster.

Both engines take the same jobs and give the same results: ``fn(job)`` runs once per job in a
worker process and returns its result (it catches its own errors, so a failing job is a
result, not an exception); results come back as they finish, each with its job's index.

A worker that *dies* (a crash in a native library, the kernel's OOM killer, a killed machine)
is the engines' business: the job it was running is run once more and, if its worker dies
again, reported as ``died(job, reason)``. The other jobs' results are never lost.

- ``local`` (the default): a pool of spawned processes. A dying process breaks the whole pool
  (every pending job fails with ``BrokenProcessPool``), so the jobs it left unfinished are run
  again each in a process of its own: the job that kills its process cannot take another
  with it the second time.
- ``dask``: a ``dask.distributed`` cluster, one task per job: a local cluster of ``workers``
  single-threaded worker processes, or the running cluster whose scheduler is at ``address``.
  Each worker needs radist_ros installed (the same version) and must see the bag paths. A
  cluster it starts has :data:`CLUSTER_CONFIG` (a task whose worker dies is rescheduled once,
  then reported as ``KilledWorker``); a cluster at an address keeps its own settings (Dask's
  default: 3 reruns; the README says how to give it the same).
"""

from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

ENGINES = ('local', 'dask')
DIED_TWICE = 'its worker process died twice replaying it'
# The settings of a Dask cluster that radist starts; with them a replay task takes 5 % longer
# than on the local pool, without them 20 % (docs/benchmarks.md). A dead worker's task is rerun
# once. No statistical profiler (it samples the task's stack every 10 ms) and slower periodic
# checks (the event loop's 20 ms tick, the 0.1 s memory monitor wake the worker's GIL).
# No MALLOC_TRIM_THRESHOLD_ in the workers' environment: set explicitly, it turns off glibc's
# adaptive mmap threshold and every image-sized array is a fresh mmap; the thread variables
# stay (one thread per worker).
CLUSTER_CONFIG = {
    'distributed.scheduler.allowed-failures': 1,
    'distributed.worker.profile.enabled': False,
    'distributed.admin.tick.interval': '1s',
    'distributed.admin.system-monitor.interval': '5s',
    'distributed.worker.memory.monitor-interval': '1s',
    'distributed.nanny.pre-spawn-environ': {'OMP_NUM_THREADS': 1, 'MKL_NUM_THREADS': 1,
                                            'OPENBLAS_NUM_THREADS': 1},
}


class EngineError(RuntimeError):
    """An engine that cannot be used: not installed, or no scheduler at the address."""


def run_jobs(fn: Callable[[object], dict], jobs: list, died: Callable[[object, str], dict],
             engine: str = 'local', workers: int = 1,
             address: str | None = None) -> Iterator[tuple[int, dict]]:
    """Yield ``(index, result)`` for every job, as they finish, on ``engine``."""
    if engine == 'local':
        if address:
            raise EngineError('--address is for a distributed engine (--engine dask)')
        return _local(fn, jobs, died, workers)
    if engine == 'dask':
        return _dask(fn, jobs, died, workers, address)
    raise EngineError(f'unknown engine {engine!r} (one of {", ".join(ENGINES)})')


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawned, not forked: a fork of a process with threads (rclpy's, OpenBLAS's, a test
    # runner's) can copy a held lock into the worker, which then hangs in its first call
    return ProcessPoolExecutor(max_workers=max(1, workers), mp_context=get_context('spawn'))


def _local(fn, jobs, died, workers) -> Iterator[tuple[int, dict]]:
    unfinished = []
    with _pool(workers) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except BrokenProcessPool:
                unfinished.append(futures[future])
    for i in sorted(unfinished):
        with _pool(1) as pool:
            try:
                yield i, pool.submit(fn, jobs[i]).result()
            except BrokenProcessPool:
                yield i, died(jobs[i], DIED_TWICE)


def _dask(fn, jobs, died, workers, address) -> Iterator[tuple[int, dict]]:
    try:
        import dask
        from dask.distributed import Client, KilledWorker, LocalCluster, as_completed
    except ImportError as err:
        raise EngineError(f'the dask engine needs dask.distributed ({err}); install it with '
                          "pip install 'radist_ros[dask]'") from None
    with dask.config.set(CLUSTER_CONFIG):
        cluster = None
        try:
            if address is None:
                cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                       processes=True, dashboard_address=None)
            try:
                client = Client(address or cluster, timeout='5s')
            except OSError as err:
                raise EngineError(f'no Dask scheduler at {address}: {err}') from None
            with client:
                yield from _bounded(client, fn, jobs, died, as_completed, KilledWorker)
        finally:
            if cluster is not None:
                cluster.close()


def _bounded(client, fn, jobs, died, as_completed, KilledWorker) -> Iterator[tuple[int, dict]]:
    """
    Run the jobs on ``client``'s cluster with no more tasks in flight than it has worker threads.

    A task waits at the driver, never in a worker's queue, so a worker that dies takes only the
    task it was running (Dask counts a death against every task assigned to the worker, and would
    report an innocent bag queued behind one that kills its process).
    """
    waiting = list(enumerate(jobs))[::-1]
    futures = {}
    running = as_completed()

    def submit_while_free():
        free = sum(client.nthreads().values()) - len(futures)
        for _ in range(min(max(free, 0 if futures else 1), len(waiting))):
            i, job = waiting.pop()
            # pure=False: a bag replayed twice is two tasks, never a cached result
            future = client.submit(fn, job, pure=False)
            futures[future] = i
            running.add(future)

    submit_while_free()
    for future in running:
        i = futures.pop(future)
        try:
            result = future.result()
        except KilledWorker:
            result = died(jobs[i], DIED_TWICE)
        except Exception as err:  # the task's own errors are results already
            result = died(jobs[i], f'the dask task failed: {type(err).__name__}: {err}')
        submit_while_free()
        yield i, result
