"""Running a study in chunks: planning, batch groups, backends, chunk files, resuming.

Two passes, each over chunks that a backend runs in parallel:

1. *plan*: cases 0 .. N - 1 in index-order chunks of ``chunk_size``; each case is
   drawn, labelled from its spectra and given its schedule (:func:`.labels.plan_case`).
   Written to ``DIR/chunks/plan-XXXX.json``.
2. *simulate*: the batch runner needs one sample rate, one duration and one DOF count
   per batch, so the planned cases are grouped by (sample rate, padded duration, DOFs),
   groups in increasing order, each group chunked in index order; each chunk is one
   :func:`~dr_adaptation.streaming.run_batch_statistics` call (memory ~ the chunk
   size, not N). Written to ``DIR/chunks/chunk-XXXX.json``.

Chunk files are written atomically (a temporary file, then ``os.replace``) as each
chunk finishes; a rerun with the same ``--out`` reuses every chunk file whose cases
match, after checking ``DIR/fingerprint.json`` (study, base scenario, seed, cases).

Backends: local worker processes (``spawn`` context, one BLAS thread each), the calling
process (``workers = 0``), or a running Dask distributed cluster (``scheduler``;
``distributed`` is imported only then). The results do not depend on the backend. The
draws, labels and schedules do not depend on the chunking either; the simulated values
of a case may differ in the last bits (about 1e-14 relative) with another chunk size,
as the batch plant's vectorised map rounds differently for other batch widths, which
is why the chunk size is part of the fingerprint.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from itertools import groupby
from pathlib import Path
from typing import Any, NamedTuple

from .config import Study, StudyConfig, StudyError
from .family import case_scenario
from .labels import plan_case, plan_timing
from .outcome import case_outcome

#: Bumped when the chunk files change meaning (part of the fingerprint).
FORMAT = 1
#: Environment of the worker processes: tiny matrices, one BLAS thread is fastest.
WORKER_ENVIRONMENT = {'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1',
                      'MKL_NUM_THREADS': '1'}

Task = dict[str, Any]
Result = list[dict[str, Any]]


# --- the work of one chunk (runs in a worker) ----------------------------------------

def plan_chunk(task: Task) -> Result:
    """Plan the cases ``task['indices']`` (pass 1)."""
    config = StudyConfig.model_validate(task['study'])
    return [plan_case(config, task['base_document'], index) for index in task['indices']]


def simulate_chunk(task: Task) -> Result:
    """Simulate the planned cases ``task['plans']`` in one batch (pass 2)."""
    from ..streaming import run_batch_statistics

    config = StudyConfig.model_validate(task['study'])
    plans = task['plans']
    scenarios = [case_scenario(task['base_document'], config, plan['inputs'],
                               plan['noise_seed'], plan_timing(plan), plan['index'])
                 for plan in plans]
    statistics = run_batch_statistics(scenarios, config.schedule.passive_window)
    return [case_outcome(plan, stats, config)
            for plan, stats in zip(plans, statistics, strict=True)]


# --- chunking ------------------------------------------------------------------------

def index_chunks(cases: int, chunk_size: int) -> list[list[int]]:
    """Cases 0 .. cases - 1 in index order, ``chunk_size`` per chunk."""
    return [list(range(start, min(start + chunk_size, cases)))
            for start in range(0, cases, chunk_size)]


def batch_key(plan: Mapping[str, Any]) -> tuple[float, int, int]:
    """Return what the cases of one batch share: sample rate, samples, DOFs."""
    return float(plan['sample_rate_hz']), int(plan['n_samples']), int(plan['dofs'])


def batch_chunks(plans: Iterable[Mapping[str, Any]],
                 chunk_size: int) -> list[list[Mapping[str, Any]]]:
    """Group planned cases by :func:`batch_key` (in increasing order), chunk each group."""
    ordered = sorted(plans, key=lambda plan: (batch_key(plan), plan['index']))
    chunks: list[list[Mapping[str, Any]]] = []
    for _, group in groupby(ordered, key=batch_key):
        members = list(group)
        chunks.extend(members[start:start + chunk_size]
                      for start in range(0, len(members), chunk_size))
    return chunks


# --- files ---------------------------------------------------------------------------

def write_json_atomic(path: Path, document: Any) -> None:
    """Write strict JSON to a temporary file beside ``path``, then rename it over."""
    from ..cli.common import json_safe

    temporary = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    temporary.write_text(json.dumps(json_safe(document), allow_nan=False) + '\n',
                         encoding='utf-8')
    os.replace(temporary, path)


def read_chunk(path: Path, indices: Sequence[int]) -> Result | None:
    """Return a finished chunk's results; None if absent, unreadable or of other cases."""
    try:
        document = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None
    if not isinstance(document, dict) or document.get('indices') != list(indices):
        return None
    results = document.get('results')
    return results if isinstance(results, list) and len(results) == len(indices) else None


def fingerprint(config: StudyConfig, base_document: Mapping[str, Any]) -> str:
    """sha256 of what decides the results: the study (seed, cases included) and base."""
    text = json.dumps({'format': FORMAT, 'study': config.model_dump(mode='json'),
                       'base_scenario': base_document}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode('utf-8')).hexdigest()


def prepare_directory(out: Path, study: Study, restart: bool) -> Path:
    """Check (or write) ``DIR/fingerprint.json``; return ``DIR/chunks``.

    Raises
    ------
    StudyError
        If ``out`` holds chunks of another study and ``restart`` is false.
    """
    chunks = out / 'chunks'
    stamp = out / 'fingerprint.json'
    expected = fingerprint(study.config, study.base_document)
    if stamp.exists() and not restart:
        try:
            found = json.loads(stamp.read_text(encoding='utf-8')).get('fingerprint')
        except (OSError, ValueError, AttributeError):
            found = None
        if found != expected:
            msg = (f'--out {out} holds the chunks of another study (its fingerprint.json '
                   'differs: the study file, its base scenario, the seed or the case count '
                   'changed); use another --out, or --restart to discard them')
            raise StudyError(msg)
    if restart and chunks.exists():
        shutil.rmtree(chunks)
    chunks.mkdir(parents=True, exist_ok=True)
    config = study.config
    write_json_atomic(stamp, {'fingerprint': expected, 'study': study.path,
                              'base_scenario': study.base_path, 'seed': config.seed,
                              'cases': config.cases, 'chunk_size': config.chunk_size})
    return chunks


# --- backends ------------------------------------------------------------------------

class Backend:
    """Runs chunk tasks and yields ``(task number, result)`` as each one finishes."""

    def run(self, function: Callable[[Task], Result],
            tasks: Sequence[Task]) -> Iterator[tuple[int, Result]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers."""


class InProcessBackend(Backend):
    """The calling process, one task after the other (``--workers 0``)."""

    def run(self, function: Callable[[Task], Result],
            tasks: Sequence[Task]) -> Iterator[tuple[int, Result]]:
        for number, task in enumerate(tasks):
            yield number, function(task)


class ProcessBackend(Backend):
    """Local worker processes (``spawn``: no state inherited from the caller)."""

    def __init__(self, workers: int) -> None:
        for name, value in WORKER_ENVIRONMENT.items():  # inherited by the workers
            os.environ.setdefault(name, value)
        self._executor = ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context('spawn'))

    def run(self, function: Callable[[Task], Result],
            tasks: Sequence[Task]) -> Iterator[tuple[int, Result]]:
        futures: dict[Future[Result], int] = {
            self._executor.submit(function, task): number for number, task in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)


class DaskBackend(Backend):
    """The same tasks on a running Dask distributed cluster.

    The workers must import this package (the same environment); start them with
    ``OPENBLAS_NUM_THREADS=1`` (and one thread per worker) for the speed of the local
    backend.
    """

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as err:  # pragma: no cover - it is in requirements.txt
            msg = f'--scheduler needs dask[distributed] ({err})'
            raise StudyError(msg) from None
        try:
            self._client: Any = Client(address, timeout='20s')  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as err:
            msg = f'--scheduler {address}: cannot connect to the Dask scheduler ({err})'
            raise StudyError(msg) from None

    def run(self, function: Callable[[Task], Result],
            tasks: Sequence[Task]) -> Iterator[tuple[int, Result]]:
        from distributed import as_completed as dask_completed

        futures = self._client.map(function, list(tasks), pure=False)
        numbers = {future.key: number for number, future in enumerate(futures)}
        try:
            for future in dask_completed(futures):  # type: ignore[no-untyped-call]
                yield numbers[future.key], future.result()
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        self._client.close()


def make_backend(workers: int, scheduler: str | None) -> Backend:
    """:class:`DaskBackend` for a scheduler address, else local processes or in-process."""
    if scheduler:
        return DaskBackend(scheduler)
    if workers == 0:
        return InProcessBackend()
    return ProcessBackend(workers)


# --- the study -----------------------------------------------------------------------

class StudyRun(NamedTuple):
    """The outcome of every case, in index order, and how the run went."""

    outcomes: list[dict[str, Any]]
    wall_seconds: float
    chunks: int  #: simulation chunks
    reused: int  #: simulation chunks found finished in DIR/chunks
    simulated_samples: int  #: case-samples simulated by this run


def _run_chunks(backend: Backend, function: Callable[[Task], Result], tasks: Sequence[Task],
                paths: Sequence[Path], indices: Sequence[Sequence[int]], desc: str,
                progress: bool) -> tuple[list[Result], list[int]]:
    """Reuse finished chunk files, run the rest, write each result as it arrives.

    Returns the results of every chunk and the numbers of the chunks that were run.
    """
    from tqdm import tqdm  # type: ignore[import-untyped]

    results: list[Result | None] = [read_chunk(path, ids) for path, ids in zip(
        paths, indices, strict=True)]
    todo = [number for number, result in enumerate(results) if result is None]
    done = sum(len(ids) for ids, result in zip(indices, results, strict=True) if result)
    total = sum(len(ids) for ids in indices)
    # Longest chunks first: the last chunk to finish is a short one.
    todo.sort(key=lambda number: -tasks[number].get('cost', 0))
    with tqdm(total=total, initial=done, unit='case', desc=desc, disable=not progress,
              smoothing=0.1, dynamic_ncols=True) as bar:
        for position, result in backend.run(function, [tasks[n] for n in todo]):
            number = todo[position]
            write_json_atomic(paths[number], {'indices': list(indices[number]),
                                              'results': result})
            results[number] = result
            bar.update(len(indices[number]))
    return [result for result in results if result is not None], todo


def run_study(study: Study, out: Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True,
              restart: bool = False) -> StudyRun:
    """Plan and simulate every case of ``study`` into ``out`` (resuming finished chunks).

    Parameters
    ----------
    study : Study
        The validated study (``config.cases`` and ``config.seed`` as run).
    out : Path
        The output directory (``chunks/`` and ``fingerprint.json`` are written here).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 0: the calling process).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler: run the chunks there instead.
    progress : bool
        Show tqdm progress bars (stderr).
    restart : bool
        Discard the chunks of another study in ``out`` instead of refusing.
    """
    started = time.perf_counter()
    config = study.config
    chunk_dir = prepare_directory(out, study, restart)
    common = {'study': config.model_dump(mode='json'), 'base_document': study.base_document}
    plan_ids = index_chunks(config.cases, config.chunk_size)
    count = (os.cpu_count() or 1) if workers is None else workers
    backend = make_backend(count, scheduler)
    try:
        plan_results, _ = _run_chunks(
            backend, plan_chunk, [{**common, 'indices': ids} for ids in plan_ids],
            [chunk_dir / f'plan-{n:04d}.json' for n in range(len(plan_ids))], plan_ids,
            'label', progress)
        plans = [plan for chunk in plan_results for plan in chunk]
        chunks = batch_chunks(plans, config.chunk_size)
        costs = [sum(int(plan['n_samples']) for plan in chunk) for chunk in chunks]
        tasks = [{**common, 'plans': list(chunk), 'cost': cost}
                 for chunk, cost in zip(chunks, costs, strict=True)]
        results, ran = _run_chunks(
            backend, simulate_chunk, tasks,
            [chunk_dir / f'chunk-{n:04d}.json' for n in range(len(chunks))],
            [[plan['index'] for plan in chunk] for chunk in chunks], 'simulate', progress)
    finally:
        backend.close()
    outcomes = sorted((case for chunk in results for case in chunk),
                      key=lambda case: case['index'])
    return StudyRun(outcomes, time.perf_counter() - started, len(chunks),
                    len(chunks) - len(ran), sum(costs[number] for number in ran))
