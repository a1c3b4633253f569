"""Run a study's chunks on Dask (or in this process), writing each chunk's rows as it finishes.

A chunk is ``(controller, index)`` over samples ``index * chunk_size ...``; its rows go to
``chunks/<digest>-<controller>-<index>.parquet`` (written to a temporary name, then renamed,
so a killed process leaves whole files or none). ``--resume`` skips the chunks that exist, so
the finished table holds every row exactly once, with the values of an uninterrupted run.
"""
from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from . import sampling
from .runs import run_chunk
from .spec import Study, StudyError

CONNECT_TIMEOUT = 10.0  # s: an unreachable scheduler is refused after this, before any work
WORKER_CONFIG = {
    # The nanny's MALLOC_TRIM_THRESHOLD_=65536 also fixes glibc's mmap threshold, so every array
    # of >= 128 KiB the batched loop allocates was a fresh mmap: 1e6 page faults and +50 % CPU
    # for the Sobol' example (4.6 vs 3.0 CPU s in one process with the variable set). glibc's own
    # dynamic thresholds instead.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # The statistical profiler's 10 ms stack sampling: ~15 % of a worker's CPU here.
    "distributed.worker.profile.enabled": False,
}
"""dask config of the local cluster's workers (for your own ``dask worker``: the same keys)."""


@dataclass(frozen=True)
class Chunk:
    controller: int
    index: int
    start: int
    stop: int

    def file(self, study: Study) -> str:
        return f"{study.digest()}-{study.controllers[self.controller].name}-{self.index:05d}.parquet"


def chunks(study: Study) -> list[Chunk]:
    n, size = sampling.count(study), study.chunk_size
    return [Chunk(c, i, s, min(s + size, n)) for c in range(len(study.controllers))
            for i, s in enumerate(range(0, n, size))]


class ChunkStore:
    """Parquet files of finished chunks under ``folder``, for one study digest."""

    def __init__(self, folder: Path, study: Study) -> None:
        self.folder, self.study = folder, study
        folder.mkdir(parents=True, exist_ok=True)
        others = [p.name for p in folder.glob("*.parquet") if not p.name.startswith(study.digest())]
        if others:
            raise StudyError(f"{folder} holds chunks of another study ({others[0]}): the study file changed "
                             "since that run; start a new run instead of --resume")

    def done(self, chunk: Chunk) -> bool:
        return (self.folder / chunk.file(self.study)).is_file()

    def write(self, chunk: Chunk, rows: dict[str, np.ndarray]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        final = self.folder / chunk.file(self.study)
        tmp = final.with_suffix(f".tmp{os.getpid()}")
        pq.write_table(pa.table(rows), tmp)
        os.replace(tmp, final)

    def table(self):
        """All rows, ordered by controller (as in the study) then sample."""
        import pyarrow.parquet as pq

        files = [self.folder / c.file(self.study) for c in chunks(self.study)]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise StudyError(f"{len(missing)} chunks missing (first {missing[0]}): run again with --resume")
        return pq.read_table(files).to_pandas()


def connect(scheduler: str | None, workers: int, security=None, timeout: float = CONNECT_TIMEOUT):
    """A Dask client: on ``scheduler`` (e.g. tcp://host:8786, tls://...), else a loopback LocalCluster."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=timeout, security=security, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f"--scheduler {scheduler}: no scheduler answered within {timeout:g} s ({exc}); give "
                             "a running scheduler's address, e.g. tcp://127.0.0.1:8786 or tls://host:8786, "
                             "or leave --scheduler out for a local cluster") from None
    import dask

    with dask.config.set(WORKER_CONFIG):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=40)
    return Client(cluster, set_as_default=False)


def execute(study: Study, store: ChunkStore, client=None,
            advance: Callable[[int], None] = lambda n: None) -> int:
    """Run every chunk ``store`` lacks, on ``client`` (None: in this process); returns runs computed."""
    todo = [c for c in chunks(study) if not store.done(c)]
    if client is None:
        for c in todo:
            store.write(c, run_chunk(study, c.controller, c.start, c.stop))
            advance(c.stop - c.start)
        return sum(c.stop - c.start for c in todo)
    from distributed import as_completed

    # Keys of this call alone. scatter's default key is the study's hash: a second run of the same
    # study on one client (a bench, a notebook) re-scattered under the old key while the release
    # of the previous call's future was still on its way, and the scheduler then dropped the
    # fresh copy and cancelled every chunk ("lost dependencies"; dask/distributed#8576). The
    # chunk tasks take the same token so no call ever shares a key with an earlier one.
    token = uuid.uuid4().hex[:8]
    [study_f] = client.scatter([study], broadcast=True, hash=False)
    keys = [f"dvsa-study-{c.file(study)[:-8]}-{token}" for c in todo]
    futures = client.map(run_chunk, [study_f] * len(todo), [c.controller for c in todo],
                         [c.start for c in todo], [c.stop for c in todo], key=keys, retries=2)
    by_key = dict(zip(keys, todo))
    for fut in as_completed(futures, loop=client.loop):
        c = by_key[fut.key]
        store.write(c, fut.result())
        fut.release()
        advance(c.stop - c.start)
    return sum(c.stop - c.start for c in todo)


def progress_bar(total: int, done: int, enabled: bool = True):
    """A rich progress bar of runs done and the rate [runs/s]; returns (context manager, advance)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    start = time.monotonic()
    counted = {"n": 0}
    prog = Progress(TextColumn("study"), BarColumn(), MofNCompleteColumn(), TextColumn("runs"),
                    TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), disable=not enabled, transient=False)
    task = prog.add_task("runs", total=total, completed=done, rate="")

    def advance(n: int) -> None:
        counted["n"] += n
        rate = counted["n"] / max(time.monotonic() - start, 1e-9)
        prog.update(task, advance=n, rate=f"{rate:,.0f} runs/s")

    return prog, advance


def chunk_runs(items: Iterable[Chunk]) -> int:
    return sum(c.stop - c.start for c in items)
