"""The one base class of the errors that a user's input or request causes.

:class:`UserError` is what the command line catches: it prints the message as one line
(``cdpr-cosim: error: <message>``) and exits with status 2, never with a traceback. Every refused input
derives from it: :class:`~cdpr_cosim.scenario.validation.ScenarioError` (scenario files, command-line overrides) and
its :class:`~cdpr_cosim.studies.study.StudyError`, :class:`~cdpr_cosim.fmu.build.BuildError` (an FMU that
cannot be built as asked: an unknown name or parameter, no C compiler) and its
:class:`~cdpr_cosim.fmu.export.ExportError` (``cdpr-cosim export`` and its ``--param``),
:class:`~cdpr_cosim.studies.executors.ExecutorError` (no scheduler at ``--scheduler``),
:class:`~cdpr_cosim.runs.output_dir.OutputError` (an ``--out`` that cannot take a run),
:class:`~cdpr_cosim.runs.replay.ReplayError` (a run.json that cannot be replayed),
:class:`~cdpr_cosim.cache.CacheError` (an unusable ``$CDPR_COSIM_CACHE``) and
:class:`~cdpr_cosim.cosim.noise.NoiseSpecError`.

This module imports nothing of the package, so that every layer of it can use it.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["UserError", "run_command"]


class UserError(Exception):
    """A mistake in what the user gave (a file, a key, an option) or asked for; the message is one line that
    names the file and the key or option where there is one."""


def run_command(main: Callable[[], int | None], prog: str) -> int:
    """Run a script's ``main()`` (a benchmark, a study module run with ``python -m``) as the command line runs a
    verb: a :class:`UserError` becomes one line on stderr, ``<prog>: error: <message>``, and status 2, Ctrl-C
    one line and status 130; anything else propagates. Returns the exit status (``main``'s, 0 for None)."""
    import sys

    try:
        status = main()
    except UserError as exc:
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0 if status is None else int(status)
