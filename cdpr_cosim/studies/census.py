"""Noise censuses: a scenario run over N noise seeds, the probability of each outcome with its 95 % interval.

``cdpr-cosim census SCENARIO [SCENARIO ...] --seeds N [--first S]`` runs every scenario with the seeds
S .. S + N - 1 (the run's seed, ``[run] seed``, which each ``[[noise]]`` entry without a seed of its own
follows: entry i gets seed + i, as in ``cdpr-cosim run SCENARIO --seed S``) and sorts each run into *ends
well*, *completes badly* or *fails* (:class:`~cdpr_cosim.studies.census_runner.CensusCriteria`). The pieces:

- :mod:`~cdpr_cosim.studies.census_runner`: the workers keep one set-up co-simulation per scenario and run
  seed after seed in it, the rows bit for bit the metrics of ``cdpr-cosim run SCENARIO --seed S``.
- :mod:`~cdpr_cosim.studies.census_rows`: the append-only journal that makes a census resumable, census.csv.
- :mod:`~cdpr_cosim.studies.census_report`: the Wilson intervals, census.md, census.json, the figures.

The jobs (a few seeds of one scenario each) go to the executors of a sweep (:mod:`.executors`: this process,
local worker processes, a Dask cluster). Rows do not depend on which worker ran a seed nor in which order: a
run depends on its scenario and seed alone. Ctrl-C stops the workers; the journal keeps every finished run,
and the same command resumes the census. A SIGTERM is a Ctrl-C.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_cosim.cosim.component import file_sha256
from cdpr_cosim.cosim.recorder import atomic_write_text
from cdpr_cosim.runs.output_dir import DirectoryLock, prepare_directory
from cdpr_cosim.scenario.bounds import MAX_SEED
from cdpr_cosim.scenario.parse import with_overrides
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.studies.census_report import markdown, plot_census, scenario_summary
from cdpr_cosim.studies.census_rows import CensusError, Journal
from cdpr_cosim.studies.census_runner import CensusCriteria, CensusJob, run_chunk, scenario_digest

#: the most seeds of one census (per scenario; the parent keeps one line of text, about 0.3 kB, per run)
MAX_CENSUS_SEEDS = 1_000_000
#: what a census worker imports (preloaded into the local workers' forkserver: :func:`.executors.preload_workers`)
WORKER_MODULES = ("cdpr_cosim.studies.census_runner", "cdpr_cosim.system.robot_loop")
#: the most seeds a job carries (fewer when there are few seeds per worker, so that all workers get some)
MAX_CHUNK = 8


@dataclass
class CensusResult:
    """What :func:`run_census` found: ``summaries`` by scenario name (:func:`scenario_summary`), the sorted
    ``rows``, the runs done now (``ran``; the others came from the journal), ``errors`` (jobs that produced no
    rows: the message per seed), the wall time and the executor."""

    summaries: dict[str, dict]
    rows: list[dict]
    ran: int
    errors: dict[tuple[str, int], str]
    wall_time_s: float
    executor: str
    out_dir: Path
    files: list[Path] = field(default_factory=list)


def check_census(scenarios: list[Scenario], n_seeds: int, first: int) -> None:
    """Refuse (CensusError) what cannot be a census: no scenario, N outside 1..MAX_CENSUS_SEEDS, a first seed
    below 0, seeds (and the noise seeds derived from them) beyond the valid range, a scenario without noise
    or whose noise does not follow the run's seed, two scenarios of the same name."""
    if not scenarios:
        raise CensusError("census: give at least one scenario")
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or not 1 <= n_seeds <= MAX_CENSUS_SEEDS:
        raise CensusError(f"census: --seeds must be an integer in 1..{MAX_CENSUS_SEEDS}, got {n_seeds!r:.40}")
    if isinstance(first, bool) or not isinstance(first, int) or first < 0:
        raise CensusError(f"census: --first must be an integer >= 0, got {first!r:.40}")
    names = [sc.name for sc in scenarios]
    for sc in scenarios:
        where = str(sc.source or sc.name)
        if names.count(sc.name) > 1:
            raise CensusError(f"census: two scenarios are called '{sc.name}'; give each its own [run] name")
        following = [i for i, e in enumerate(sc.noise) if e.seed is None]
        if not sc.noise:
            raise CensusError(f"{where}: the scenario has no [[noise]]: every seed would give the same run")
        if not following:
            raise CensusError(f"{where}: every [[noise]] entry has a seed of its own: the run's seed changes nothing")
        last = first + n_seeds - 1 + following[-1]
        if last > MAX_SEED:
            raise CensusError(f"{where}: seeds {first}..{first + n_seeds - 1} overflow: noise[{following[-1]}] "
                              f"would get seed {last}, beyond {MAX_SEED}")


def prepared_scenario(sc: Scenario) -> tuple[Scenario, dict[str, str], dict[str, str]]:
    """The scenario with its FMU files named (built once here), the project FMUs among them by name, and every
    file's SHA-256; refuses an infeasible start before anything runs."""
    from cdpr_cosim.fmu.catalog import FMU_NAMES
    from cdpr_cosim.system.robot_loop import fmu_files, start_equilibrium

    start_equilibrium(sc)
    files = {inst: Path(p) for inst, p in fmu_files(sc).items()}
    built = {inst: FMU_NAMES[inst] for inst in files if inst not in sc.fmus}
    out = dataclasses.replace(sc, fmus=files)
    return out, built, {inst: file_sha256(p) for inst, p in files.items()}


@contextlib.contextmanager
def sigterm_is_ctrl_c() -> Iterator[None]:
    """Within the block a SIGTERM raises KeyboardInterrupt (in the main thread), so that the census kills and
    reaps its workers and keeps its journal, as for Ctrl-C."""

    def interrupt(signum, frame) -> None:  # noqa: ANN001
        raise KeyboardInterrupt

    previous = None
    with contextlib.suppress(ValueError):  # not the main thread: nothing to install
        previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def locked_journal(out_dir: Path, arguments: dict, journal: type[Journal] = Journal) -> tuple[Path, DirectoryLock,
                                                                                           Journal]:
    """(the output directory made ready, its lock, the journal of ``arguments`` opened or resumed in it): a
    second study into the same journal at once is refused; the lock is released when the journal is refused."""
    shown = out_dir
    out_dir = prepare_directory(Path(out_dir))
    lock = DirectoryLock(out_dir, shown)
    try:
        return out_dir, lock, journal(out_dir, arguments)
    except BaseException:
        lock.release()
        raise


def census_arguments(scenarios: list[Scenario], n_seeds: int, first: int, criteria: CensusCriteria,
                     hashes: list[dict[str, str]]) -> dict:
    """What the rows of a census depend on (the journal's first line): scenarios, seeds, criteria, FMUs."""
    return {"scenarios": [{"name": sc.name, "digest": scenario_digest(sc), "fmu_sha256": h}
                          for sc, h in zip(scenarios, hashes, strict=True)],
            "seeds": n_seeds, "first": first, "criteria": dataclasses.asdict(criteria)}


def run_census(scenarios: list[Scenario], n_seeds: int, out_dir: Path, first: int = 0,
               criteria: CensusCriteria | None = None, executor=None, progress: bool = False,  # noqa: ANN001
               plots: bool = True) -> CensusResult:
    """Run the census (see the module docstring) and write census_rows.csv (as jobs finish), census.csv,
    census.json, census.md and, with ``plots``, the figures into ``out_dir``.

    ``executor``: one of :mod:`cdpr_cosim.studies.executors` (default: local processes, one per core), closed
    only when made here; Ctrl-C cancels it and re-raises. A scenario's ``real_time_factor`` is not applied."""
    from cdpr_cosim.cosim.normals import kernel_available as normals_kernel
    from cdpr_cosim.studies.census_scan import kernel_available as scan_kernel
    from cdpr_cosim.studies.executors import drain, make_executor, preload_workers
    from cdpr_cosim.system.robot_loop import start_equilibrium

    criteria = criteria or CensusCriteria()
    check_census(scenarios, n_seeds, first)
    preload_workers(WORKER_MODULES)  # local workers start with the runner imported (once, in the forkserver)
    # pacing changes no row, only the wall time of every seed: the census runs as fast as it can
    scenarios = [dataclasses.replace(sc, real_time_factor=None) for sc in scenarios]
    for sc in scenarios:  # the first and last seed through the run's own checks (--seed)
        for seed in (first, first + n_seeds - 1):
            try:
                with_overrides(sc, seed=seed)
            except ScenarioError as exc:
                raise CensusError(str(exc)) from None
    prepared = [prepared_scenario(sc) for sc in scenarios]
    starts = [start_equilibrium(sc) for sc, _, _ in prepared]  # solved once, here: the workers import no solver
    normals_kernel(), scan_kernel()  # the C kernels built here (cached) rather than by every worker at once
    names = [sc.name for sc in scenarios]
    arguments = census_arguments(scenarios, n_seeds, first, criteria, [h for _, _, h in prepared])
    out_dir, lock, journal = locked_journal(out_dir, arguments)
    t0 = time.perf_counter()
    own = executor is None
    bar = None
    errors: dict[tuple[str, int], str] = {}
    ran = 0
    signals = contextlib.ExitStack()
    signals.callback(lock.release)
    signals.enter_context(sigterm_is_ctrl_c())
    try:
        todo = [(i, s) for i in range(len(scenarios)) for s in range(first, first + n_seeds)
                if not journal.done(names[i], s)]
        if todo and own:
            executor = make_executor(None, None)
        chunk = max(1, min(MAX_CHUNK, math.ceil(len(todo) / (4 * max(getattr(executor, "workers", 1), 1)))))
        tickets: dict[int, CensusJob] = {}
        for i, (sc, built, _) in enumerate(prepared):
            seeds = [s for j, s in todo if j == i]
            for k in range(0, len(seeds), chunk):
                job = CensusJob(i, sc, tuple(seeds[k:k + chunk]), criteria, built, starts[i])
                tickets[executor.submit(run_chunk, job)] = job
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), unit="run", desc="census", leave=False)

        def done(job: CensusJob, rows: list[dict], error: BaseException | None) -> None:
            nonlocal ran
            if error is not None:
                errors.update({(names[job.index], s): f"{type(error).__name__}: {error}" for s in job.seeds})
            else:
                journal.append([(names[job.index], row) for row in rows])
                ran += len(rows)

        drain(executor, tickets, done, None if bar is None else lambda job: bar.update(len(job.seeds)))
    except KeyboardInterrupt:
        if executor is not None:
            executor.close(cancel=True)
        raise
    finally:
        signals.close()
        if bar is not None:
            bar.close()
        journal.close()
    wall = time.perf_counter() - t0
    name = "" if executor is None else executor.name
    if own and executor is not None:
        executor.close()
    rows = journal.rows(names)
    summaries = {n: scenario_summary([r for r in rows if r["scenario"] == n]) for n in names}
    result = CensusResult(summaries, rows, ran, errors, wall, name or "none (every run was in the journal)", out_dir)
    result.files = write_report(result, arguments, criteria, journal, range(first, first + n_seeds), plots)
    return result


def write_report(result: CensusResult, arguments: dict, criteria: CensusCriteria, journal: Journal,
                 seeds: range, plots: bool) -> list[Path]:
    """census.csv, census.json, census.md and the figures of a finished census."""
    out = result.out_dir
    names = list(result.summaries)
    files = [journal.path, journal.write_table(names, out)]
    per_run = result.wall_time_s / result.ran if result.ran else math.nan
    timing = (f"{result.ran} runs now ({len(result.rows) - result.ran} from the journal) in "
              f"{result.wall_time_s:.1f} s on {result.executor}" +
              (f": {per_run * 1e3:.1f} ms per run" if result.ran else ""))
    data = {"arguments": arguments, "criteria": criteria.describe(), "summaries": result.summaries,
            "errors": [{"scenario": n, "seed": s, "error": e} for (n, s), e in sorted(result.errors.items())],
            "timing": {"runs": result.ran, "wall_time_s": result.wall_time_s, "executor": result.executor}}
    atomic_write_text(out / "census.json", json.dumps(data, indent=2, default=str) + "\n")
    atomic_write_text(out / "census.md", markdown(result.summaries, criteria, seeds, timing))
    files += [out / "census.json", out / "census.md"]
    if plots and result.rows:
        files += plot_census(result.summaries, result.rows, criteria, out)
    return files
