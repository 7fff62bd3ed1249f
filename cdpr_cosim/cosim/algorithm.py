"""The master algorithm: fixed exchange step, Jacobi or Gauss-Seidel coupling.

Conventions (row k of the results is the exchange point t_k = t0 + k H):
- every component's outputs are read at t_k; its inputs are set from the outputs they are connected to;
- **Jacobi**: all inputs are set from the outputs at t_k, then every component steps t_k -> t_k+1. A
  direct-feedthrough component (the controller) therefore answers at t_k with the inputs it got at t_k-1:
  the plant applies over [t_k, t_k+1) the command computed from the state at t_k-1 (a one-step delay H).
- **Gauss-Seidel**: components step one after the other in ``order``; each takes its inputs from the latest
  outputs, including those of components already stepped to t_k+1. With the order plant, trajectory,
  controller the plant applies over [t_k, t_k+1) the command computed from the state at t_k: a sampled
  controller with zero-order hold and no delay.
Before the first step the connections are propagated len(components) times, so that feedthrough chains
start consistent (as libcosim's initialization does).
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cdpr_cosim.cosim.component import Component, ComponentError, IOBlock
from cdpr_cosim.cosim.connections import Connection, check_connections
from cdpr_cosim.cosim.monitors import Monitor, MonitorStop, check_rows
from cdpr_cosim.cosim.native import NativePlan, native_available
from cdpr_cosim.cosim.noise import NoiseSpec, NoiseSpecError, generate
from cdpr_cosim.cosim.recorder import Recorder, Results
from cdpr_cosim.timegrid import whole_multiple

ALGORITHMS = ("jacobi", "gauss-seidel")


class RunInterrupted(Exception):
    """Raised by a stop request (Ctrl-C, SIGTERM) inside the loop; the master records and stops."""


def whole_steps(stop_time: float, step: float, where: str = "simulation") -> int:
    """Number of exchange steps; refuses a stop time that is not a whole multiple of the step."""
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"{where}: step must be a positive number of seconds, not {step}")
    n = whole_multiple(stop_time, step)
    if n is None:
        raise ValueError(f"{where}: stop_time {stop_time:g} s is not a whole multiple of the step {step:g} s")
    return n


# operation codes of an exchange plan (the same numbers as native/plan.c)
OP_GATHER, OP_SET, OP_GET, OP_DOSTEP = 1, 2, 3, 4
ENGINES = ("auto", "native", "python")


@dataclass
class _Gather:
    """Copy connected outputs (indices ``src`` into the output vector) into ``dst``, adding noise rows."""

    dst: np.ndarray
    src: np.ndarray
    noise: np.ndarray | None  # (n_steps + 1, len(dst)) or None


@dataclass
class CoSimulation:
    """A configured co-simulation: components, connections, noise, exchange step, coupling order.

    ``order`` is the stepping order (Gauss-Seidel) and the component order everywhere else. ``engine``
    chooses who executes the exchange plan: ``native`` (a small C loop calling the FMUs' functions
    directly), ``python`` (the same plan interpreted in Python) or ``auto`` (native when it can be built).
    """

    components: dict[str, Component]
    connections: list[Connection]
    step: float
    stop_time: float
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    noise: list[NoiseSpec] = field(default_factory=list)
    record_every: int = 1
    start_time: float = 0.0
    engine: str = "auto"
    #: limits checked on the recorded rows after every chunk (cosim.monitors); a violation fails the run
    monitors: list[Monitor] = field(default_factory=list)
    #: "stop" (a discarded doStep fails the run) or "retry" (cosim.retry; runs the Python engine)
    on_discard: str = "stop"
    min_step: float | None = None

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm '{self.algorithm}' is not one of {ALGORITHMS}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine '{self.engine}' is not one of {ENGINES}")
        self.n_steps = whole_steps(self.stop_time - self.start_time, self.step)
        check_connections(self.components, self.connections)
        self.order = list(self.order or self.components)
        if sorted(self.order) != sorted(self.components):
            raise ValueError(f"order {self.order} must list each component once: {list(self.components)}")
        self._prepare()
        for monitor in self.monitors:
            monitor.bind(self.real_columns, self.boolean_columns)
        self.retries: list = []

    # ------------------------------------------------------------------ setup
    def _prepare(self) -> None:
        comps = [self.components[n] for n in self.order]
        self._index = {c.name: i for i, c in enumerate(comps)}
        real_out = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Real"]
        bool_out = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Boolean"]
        self.y = np.zeros(len(real_out))
        self.yb = np.zeros(max(len(bool_out), 1), dtype=np.int32)
        self.real_columns = [f"{i}.{v}" for i, v in real_out]
        self.boolean_columns = [f"{i}.{v}" for i, v in bool_out]
        position = {name: k for k, name in enumerate(real_out)}
        self.blocks: list[IOBlock] = []
        self._gets: dict[str, list[int]] = {c.name: [] for c in comps}
        offset = boffset = 0
        for c in comps:
            names = [v for i, v in real_out if i == c.name]
            if names:
                block = IOBlock(c, names, "Real", self.y[offset:offset + len(names)])
                self._gets[c.name].append(self._add_block(block))
                offset += len(names)
            bnames = [v for i, v in bool_out if i == c.name]
            if bnames:
                block = IOBlock(c, bnames, "Boolean", self.yb[boffset:boffset + len(bnames)])
                self._gets[c.name].append(self._add_block(block))
                boffset += len(bnames)
        source = {(k.dst, k.dst_var): k for k in self.connections}
        in_names = [(c.name, v) for c in comps for v in c.names("input") if (c.name, v) in source]
        for inst, var in in_names:
            conn = source[(inst, var)]
            if self.components[conn.src].variables[conn.src_var].type != "Real":
                raise ValueError(f"connection {conn}: only Real connections are supported")
        self.in_columns = [f"{i}.{v}" for i, v in in_names]
        self._gather_all = np.array([position[(source[key].src, source[key].src_var)] for key in in_names],
                                    dtype=np.intp)
        noise_all, self.noise_columns = self._noise_matrix(in_names, source)
        self._noise_all = noise_all
        self.gathers: list[_Gather] = []
        self._transfers: dict[str, list[tuple[int, int]]] = {c.name: [] for c in comps}
        for c in comps:
            cols = [j for j, (i, _) in enumerate(in_names) if i == c.name]
            if cols:
                self._transfers[c.name] = self._plan_inputs(c, [in_names[j][1] for j in cols],
                                                            self._gather_all[cols],
                                                            None if noise_all is None else noise_all[:, cols])

    def _add_block(self, block: IOBlock) -> int:
        self.blocks.append(block)
        return len(self.blocks) - 1

    def _noise_matrix(self, in_names: list[tuple[str, str]], source: dict) -> tuple[np.ndarray | None, dict]:
        """Noise over exchange steps for every connected input (None without noise), and the noise columns."""
        noise_all = None
        columns: dict[str, np.ndarray] = {}
        for stream, spec in enumerate(self.noise):
            for inst, var in spec.targets:
                if (inst, var) not in source:
                    raise NoiseSpecError(f"noise on {inst}.{var}: that input is not fed by a connection")
            values = generate(spec, self.step, self.n_steps + 1, stream)
            if noise_all is None:
                noise_all = np.zeros((self.n_steps + 1, len(in_names)))
            for j, (inst, var) in enumerate(spec.targets):
                noise_all[:, in_names.index((inst, var))] += values[:, j]
                columns[f"noise.{inst}.{var}"] = values[:, j]
        return noise_all, columns

    def _plan_inputs(self, c: Component, names: list[str], src: np.ndarray,
                     noise: np.ndarray | None) -> list[tuple[int, int]]:
        """The operations that set component ``c``'s connected inputs: SETs straight from the output vector
        for up to three contiguous runs without noise (no copy), else a GATHER into a buffer and one SET."""
        if noise is not None and not noise.any():
            noise = None
        runs = np.split(np.arange(len(src)), np.flatnonzero(np.diff(src) != 1) + 1)
        if noise is None and len(runs) <= 3:
            ops = []
            for run in runs:
                lo = int(src[run[0]])
                block = IOBlock(c, [names[j] for j in run], "Real", self.y[lo:lo + len(run)])
                ops.append((OP_SET, self._add_block(block)))
            return ops
        buffer = np.zeros(len(src))
        self.gathers.append(_Gather(buffer, np.ascontiguousarray(src, dtype=np.intp),
                                    None if noise is None else np.ascontiguousarray(noise)))
        block = IOBlock(c, names, "Real", buffer)
        return [(OP_GATHER, len(self.gathers) - 1), (OP_SET, self._add_block(block))]

    def plan(self) -> list[tuple[int, int]]:
        """The operations of one exchange step, in order (see the module docstring for the semantics)."""
        ops: list[tuple[int, int]] = []
        if self.algorithm == "jacobi":
            for name in self.order:
                ops += self._transfers[name]
            ops += [(OP_DOSTEP, self._index[name]) for name in self.order]
            for name in self.order:
                ops += [(OP_GET, b) for b in self._gets[name]]
        else:
            for name in self.order:
                ops += self._transfers[name]
                ops.append((OP_DOSTEP, self._index[name]))
                ops += [(OP_GET, b) for b in self._gets[name]]
        return ops

    # ------------------------------------------------------------------ execution
    def _execute(self, op: int, arg: int, k: int, t: float) -> None:
        """One operation in Python (the reference for native/plan.c)."""
        if op == OP_GATHER:
            g = self.gathers[arg]
            np.take(self.y, g.src, out=g.dst)
            if g.noise is not None:
                g.dst += g.noise[k]
            return
        if op == OP_DOSTEP:
            c = self.components[self.order[arg]]
            status = c.do_step(t, self.step)
            if status > 1:
                c.check(status, "fmi2DoStep")
            return
        block = self.blocks[arg]
        status = block.set() if op == OP_SET else block.get()
        if status > 1:
            kind = "Real" if block.type == "Real" else "Boolean"
            block.component.check(status, f"fmi2{'Set' if op == OP_SET else 'Get'}{kind}")

    def initialize(self) -> None:
        """Initialize every component and propagate the connections until feedthrough chains are consistent."""
        for name in self.order:
            self.components[name].initialize(self.start_time, self.stop_time)
        reads = [(OP_GET, b) for name in self.order for b in self._gets[name]]
        transfers = [op for name in self.order for op in self._transfers[name]]
        for op, arg in reads:
            self._execute(op, arg, 0, self.start_time)
        for _ in range(len(self.order)):
            for op, arg in transfers + reads:
                self._execute(op, arg, 0, self.start_time)
        if self.engine != "python" and self.on_discard != "retry":
            native_available()  # build (first use on a machine) and load the native executor now, not in run()

    def _record(self, rec: Recorder, k: int) -> None:
        if k % rec.every:
            return
        row = k // rec.every
        rec.real[row] = self.y
        if self.boolean_columns:
            rec.boolean[row] = self.yb
        rec.rows = row + 1
        if not np.isfinite(self.y).all():
            bad = [self.real_columns[i] for i in np.flatnonzero(~np.isfinite(self.y))]
            raise ComponentError(bad[0].split(".")[0], "output", 3, f"non-finite output(s) {', '.join(bad)}")

    def _run_python(self, rec: Recorder, k0: int, k1: int) -> None:
        ops = self.plan()
        H, t0 = self.step, self.start_time
        for k in range(k0, k1):
            self._k = k
            self._record(rec, k)
            t = t0 + k * H
            for op, arg in ops:
                self._execute(op, arg, k, t)

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 1000,
            should_stop: Callable[[], bool] | None = None) -> Results:
        """Run from start_time to stop_time; always returns the results recorded so far, with a status.

        The steps run in chunks of ``progress_every``; after each chunk ``progress(k, n_steps)`` is called and
        ``should_stop()`` polled. A component failure, a non-finite output, or an interruption ends the run
        with status ``failed`` or ``interrupted`` instead of raising; the rows recorded up to then are kept.
        """
        rec = Recorder(self.real_columns, self.boolean_columns, self.n_steps, self.record_every)
        n = self.n_steps
        status, reason, failure_time = "completed", "", None
        runner = self._native_runner(rec) if self.on_discard != "retry" else None
        self.engine_used = "native" if runner is not None else "python"
        execute = runner or (lambda a, b: self._run_python(rec, a, b))
        if self.on_discard == "retry":
            from cdpr_cosim.cosim.retry import run_with_retry

            min_step = self.min_step if self.min_step is not None else self.step / 16
            execute = lambda a, b: run_with_retry(self, rec, a, b, min_step)  # noqa: E731
        if self.monitors:  # a violation is found at most one chunk late: keep chunks short
            progress_every = max(1, min(progress_every, 100))
        wall = _time.perf_counter()
        k = 0
        self._k = 0
        checked = 0  # recorded rows the monitors have seen
        stopped_by = None
        try:
            while k < n:
                k_next = min(n, k + progress_every)
                execute(k, k_next)
                check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
                checked = rec.rows
                k = k_next
                self._k = k
                if progress is not None:
                    progress(k, n)
                if should_stop is not None and k < n and should_stop():
                    raise RunInterrupted("stop requested")
            self._record(rec, n)
            check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
        except MonitorStop as stop:
            status, stopped_by = "failed", "monitor"
            reason, failure_time, k = self._monitor_stop(rec, stop)
        except ComponentError as exc:
            k = self._k
            status, reason, failure_time = "failed", str(exc), self.start_time + k * self.step
            stopped_by = "component"
            if exc.function.startswith("fmi2Set") and not np.isfinite(self.y).all():  # blame the source first
                bad = [self.real_columns[i] for i in np.flatnonzero(~np.isfinite(self.y))]
                reason = f"non-finite output(s) {', '.join(bad)}, refused downstream: {exc}"
            try:  # a limit violated before the failure is the first cause
                check_rows(self.monitors, rec.real, rec.boolean, checked, rec.rows)
            except MonitorStop as stop:
                status, stopped_by = "failed", "monitor"
                reason, failure_time, k = self._monitor_stop(rec, stop)
        except RunInterrupted:  # between two chunks: the state at t_k is complete and worth its row
            status, reason, failure_time = "interrupted", "stop requested (SIGTERM)", self.start_time + k * self.step
            self._record(rec, k)
        except KeyboardInterrupt:
            k = self._k
            status, reason = "interrupted", "interrupted by the user (Ctrl-C)"
            # no extra row (the state may be mid-step): the failure time is that of the last recorded row
            failure_time = self.start_time + max(rec.rows - 1, 0) * rec.every * self.step
        self.wall_time = _time.perf_counter() - wall
        results = rec.results(self.start_time, self.step, (self.in_columns, self._gather_all, self._noise_all),
                              self.noise_columns, status, reason, failure_time)
        results.info.update(wall_time=self.wall_time, steps_done=k, engine=self.engine_used, stopped_by=stopped_by,
                            retries=list(self.retries))
        return results

    def _monitor_stop(self, rec: Recorder, stop: MonitorStop) -> tuple[str, float, int]:
        """A monitor stopped the run at recorded row ``stop.row``: keep the rows up to it (the violating row
        included); returns (reason, failure time [s] of that row, exchange steps done up to it)."""
        rec.rows = stop.row + 1
        return stop.reason, self.start_time + stop.row * rec.every * self.step, stop.row * rec.every

    def _native_runner(self, rec: Recorder) -> Callable[[int, int], None] | None:
        if self.engine == "python":
            return None
        if not native_available():
            if self.engine == "native":
                raise RuntimeError("engine 'native': the native plan executor could not be built (no C compiler?)")
            return None
        plan = NativePlan(self, rec)

        def execute(k0: int, k1: int) -> None:
            failure = plan.run(k0, k1)
            if failure is not None:
                k, op_index, status = failure
                self._k = k
                rec.rows = k // rec.every + 1 if k % rec.every == 0 else rec.rows
                if op_index < 0:
                    self._record(rec, k)  # raises with the names of the non-finite outputs
                op, arg = self.plan()[op_index]
                if op == OP_DOSTEP:
                    comp, function = self.components[self.order[arg]], "fmi2DoStep"
                else:
                    block = self.blocks[arg]
                    comp = block.component
                    function = f"fmi2{'Set' if op == OP_SET else 'Get'}{block.type}"
                comp.check(status, function)
            rec.rows = max(rec.rows, (k1 - 1) // rec.every + 1)

        return execute

    def close(self) -> None:
        for c in self.components.values():
            c.close()
