"""Run one scenario end to end: build, initialize, step, and write results.csv, run.json, summary and plots.

Whatever happens inside the loop (a component failure, a violated [limits] monitor, Ctrl-C, SIGTERM), the rows
recorded so far are written, and run.json says how the run ended. The files are written into a staging
directory beside the output directory and swapped in when results.csv, summary.txt and run.json (written last,
with the number of rows and the sha256 of the results.csv it belongs to) are complete; a previous run in the
same directory stays whole until then (:mod:`cdpr_cosim.runs.output_dir`). The plots follow. The first Ctrl-C or
SIGTERM asks the master to stop at the end of the current chunk of steps and is held off while the files are
written; a second Ctrl-C interrupts at once. A Ctrl-C or SIGTERM while the plots are drawn (or one held off
while the files were written) ends them with a KeyboardInterrupt that says the results are complete. One
handler (:class:`StopFlag`) covers the whole run, from the loop to the last plot, and only changes what it does
at each stage: there is no instant between two handlers where a signal would find the default action.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import signal
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_cosim.cosim.component import ComponentError
from cdpr_cosim.cosim.recorder import Results, RunInfo, atomic_write_text, write_json
from cdpr_cosim.runs.output_dir import RunDirectory
from cdpr_cosim.runs.record import run_record
from cdpr_cosim.scenario.schema import Scenario
from cdpr_cosim.system import robot_loop

#: exit status of a run, by how it ended (2 is a refused input, before anything ran)
EXIT_CODES = {"completed": 0, "failed": 3, "interrupted": 130}
#: exit status of a run that a [limits] monitor stopped (its status is "failed")
EXIT_MONITOR = 4


#: the columns of events.csv, one row per fired event (time [s], exchange step, the entry's number from 1; crossing:
#: a condition's crossing located within the step by linear interpolation [s], empty where there is none)
EVENT_COLUMNS = ("time", "step", "index", "name", "trigger", "action", "crossing")


def write_events_csv(fired: list[dict], path: Path) -> None:
    """events.csv: one row per fired scenario event, in the order they fired (the time ``repr``-exact)."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EVENT_COLUMNS)
    for e in fired:
        crossing = "" if e.get("crossing") is None else repr(float(e["crossing"]))
        writer.writerow([repr(float(e["time"])), e["step"], e["index"], e["name"], e["trigger"], e["action"], crossing])
    atomic_write_text(path, buf.getvalue())


@dataclass
class RunOutcome:
    results: Results
    summary: dict
    out_dir: Path | None
    files: list[Path] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        if self.results.status == "failed" and self.results.info.stopped_by == "monitor":
            return EXIT_MONITOR
        return EXIT_CODES[self.results.status]


class StopFlag:
    """SIGTERM and the first Ctrl-C (SIGINT) set the flag, which the master polls between chunks of steps; a
    second Ctrl-C raises KeyboardInterrupt at once (the master catches it and keeps the rows recorded).

    After :meth:`interrupt_from_now` the next SIGTERM or Ctrl-C raises KeyboardInterrupt at once (and the ones
    after it are ignored); after :meth:`ignore_from_now` they are counted and nothing else. ``count`` is the
    number of signals received. On exit the previous handlers are restored, or, with ``on_exit``
    (``signal.SIG_IGN`` say, for a process that ends right after), that one is installed instead."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self, on_exit: object | None = None) -> None:
        self.stop = False
        self.signal_name: str | None = None
        self.count = 0
        self._interrupting = False
        self._ignoring = False
        self._on_exit = on_exit
        self._previous: dict = {}

    def __enter__(self) -> StopFlag:
        try:
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: no signal handling
            pass
        return self

    def _handler(self, signum, frame) -> None:  # noqa: ANN001
        self.count += 1
        if self._ignoring:
            return
        if self._interrupting:
            self._ignoring = True  # one interrupt: the signals that follow cannot cut its handling short
            raise KeyboardInterrupt
        if signum == signal.SIGINT and self.stop:
            raise KeyboardInterrupt
        self.stop = True
        self.signal_name = self.signal_name or ("Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name)

    def interrupt_from_now(self) -> None:
        """From now on a SIGTERM or a Ctrl-C raises KeyboardInterrupt at once (once)."""
        self._interrupting = True

    def ignore_from_now(self) -> None:
        """From now on a SIGTERM or a Ctrl-C is counted and does nothing else (nothing is left to stop)."""
        self._ignoring = True

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            if self._on_exit is not None:
                signal.signal(sig, self._on_exit)
            else:
                signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous = {}


def simulate_series(scenarios: Iterable[Scenario], flag: StopFlag) -> Iterator[Results]:
    """:func:`simulate` each scenario in turn, all under the installed ``flag`` (a study's: one handler for all
    its runs, so that a signal ends the study and not only the run it arrives in). Once a SIGTERM or Ctrl-C has
    set the flag the series ends, without the run it cut short."""
    for sc in scenarios:
        results = simulate(sc, stop_flag=flag)
        if flag.stop:
            return
        yield results


def _bonds(cosim, columns: list[str]) -> list[dict]:
    """The wiring's power bonds as run.json stores them (cdpr_cosim.analysis.bond_audit.bond_records)."""
    from cdpr_cosim.analysis.bond_audit import bond_records

    return bond_records(cosim.wiring_bonds, columns)


def simulate(sc: Scenario, progress: bool = False, stop_flag: StopFlag | None = None) -> Results:
    """Build, initialize and run the scenario; the results' ``info`` names the FMU files and hashes used.

    ``stop_flag``: an installed :class:`StopFlag` to poll (default: one installed for the run). A step control
    with ``cap = "stability"`` must have its cap already (the caller's
    :func:`cdpr_cosim.analysis.step_cap.apply_stability_cap`; the build refuses it otherwise)."""
    cosim = robot_loop.build(sc)
    bar = None
    try:
        fmus = {"fmu_files": {n: c.path for n, c in cosim.components.items()},
                "fmu_sha256": {n: c.sha256 for n, c in cosim.components.items()}}
        try:
            cosim.initialize()
        except ComponentError as exc:
            return Results(time=np.empty(0), columns=[], data=np.empty((0, 0)), status="failed",
                           reason=f"initialization: {exc}", failure_time=0.0, info=RunInfo(**fmus))
        if progress:
            from tqdm import tqdm

            # shown only on a terminal, and only once a run has taken longer than a second
            bar = tqdm(total=cosim.n_steps, unit="step", delay=1.0, desc=sc.name, leave=False, disable=None)

        def report(k: int, n: int) -> None:
            if bar is not None:
                bar.update(k - bar.n)

        with (contextlib.nullcontext(stop_flag) if stop_flag is not None else StopFlag()) as flag:
            results = cosim.run(progress=report, progress_every=max(1, min(1000, cosim.n_steps // 100)),
                                should_stop=lambda: flag.stop)
        if results.status == "interrupted" and flag.signal_name and results.reason.startswith("stop requested"):
            results.reason = f"stop requested ({flag.signal_name})"
        results.info = dataclasses.replace(results.info, **fmus,
                                           log=[vars(r) for c in cosim.components.values() for r in c.log],
                                           bonds=_bonds(cosim, results.columns))
        return results
    finally:
        if bar is not None:
            bar.close()
        cosim.close()


@contextlib.contextmanager
def _interrupted_after_commit(out: Path, flag: StopFlag, seen: int) -> Iterator[None]:
    """While the plots and the report are drawn (the run's files are complete already), a SIGTERM or a Ctrl-C
    ends them with a KeyboardInterrupt that says so (not a silent death by signal); so does one that was held
    off while the files were written (``flag`` has counted more than the ``seen`` signals of the run itself).
    The same handler as during the run (``flag``) raises it: no handler is swapped at the commit, so no signal
    can fall between two of them (one that comes before the switch is counted, and checked after it)."""
    try:
        flag.interrupt_from_now()
        if flag.count > seen:
            flag.ignore_from_now()
            raise KeyboardInterrupt
        yield
        flag.ignore_from_now()  # the plots are done: nothing is left to interrupt
    except KeyboardInterrupt:
        flag.ignore_from_now()
        raise KeyboardInterrupt(f"while drawing the plots and the report; the run's results in {out} are complete"
                                ) from None


def run_scenario(sc: Scenario, out_dir: Path | None, progress: bool = False, plots: bool = True,
                 fmt: str = "csv", report: bool = False, animate: bool = False, exiting: bool = False) -> RunOutcome:
    """Run and, when ``out_dir`` is given, write results.<fmt> (csv, mat or parquet: cdpr_cosim.runs.results_io),
    run.json, summary.txt, the PNG plots and, with ``report`` / ``animate``, report.html / animation.html.

    The output path is checked (and locked) before the run; the results, summary and run.json are written into
    a staging directory beside it and swapped in together (:class:`~cdpr_cosim.runs.output_dir.RunDirectory`), so a
    previous run in ``out_dir`` stays whole until the new one is; the plots and the report follow. Raises
    OutputError for an unusable path, ResultsFormatError for an unknown format.

    ``exiting``: the caller ends the process once this returns (the command line). SIGTERM and Ctrl-C are then
    left ignored instead of restored to what they were, so that a signal after the work is done cannot kill
    the process on its way out: it exits with the run's own status."""
    from cdpr_cosim.analysis.bond_audit import bond_summary
    from cdpr_cosim.cosim.adaptive import step_summary
    from cdpr_cosim.runs.metrics import format_summary, summarize
    from cdpr_cosim.runs.results_io import check_format, write_results

    check_format(fmt)  # refused before the run, not after it
    staging = RunDirectory(out_dir) if out_dir is not None else None
    try:
        with StopFlag(on_exit=signal.SIG_IGN if exiting else None) as flag:
            # from here a stop request ends the run and waits until the files are complete
            results = simulate(sc, progress, flag)
            seen = flag.count  # the signals that stopped the run (or came during it); later ones are held off
            summary = summarize(results, sc)
            summary.update(bond_summary(results))
            summary.update(step_summary(results))
            outcome = RunOutcome(results, summary, None if staging is None else staging.target)
            if staging is None:
                return outcome
            stage = staging.path
            results_path = write_results(results, stage, fmt)
            (stage / "summary.txt").write_text(format_summary(summary) + "\n")
            if sc.events:
                write_events_csv(results.info.events, stage / "events.csv")
            record = run_record(sc, results)
            record["results_file"] = results_path.name
            record["results_sha256"] = hashlib.sha256(results_path.read_bytes()).hexdigest()
            record["summary"] = summary
            record["log"] = results.info.log
            write_json(record, stage / "run.json")
            staging.commit()  # the run is complete and safe from here; the plots and the report follow
            out = staging.target
            outcome.files = [out / results_path.name, out / "run.json", out / "summary.txt"]
            if sc.events:
                outcome.files.append(out / "events.csv")
            if not ((plots and len(results.time) > 1) or report or animate):
                flag.ignore_from_now()  # nothing follows the files: a signal now has nothing left to stop
                return outcome
            with _interrupted_after_commit(out, flag, seen):
                if plots and len(results.time) > 1:
                    from cdpr_cosim.runs.plots import plot_run

                    outcome.files += plot_run(results, out, sc.name, sc)
                if report or animate:
                    from cdpr_cosim.viz.report import report_run

                    outcome.files += report_run(out, record, results, report=report, animate=animate,
                                                progress=progress)
        return outcome
    finally:
        if staging is not None:
            staging.close()
