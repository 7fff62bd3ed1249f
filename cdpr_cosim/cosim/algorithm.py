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
from cdpr_cosim.cosim.noise import NoiseSpec, NoiseSpecError, generate
from cdpr_cosim.cosim.recorder import Recorder, Results

ALGORITHMS = ("jacobi", "gauss-seidel")


class RunInterrupted(Exception):
    """Raised by a stop request (Ctrl-C, SIGTERM) inside the loop; the master records and stops."""


def whole_steps(stop_time: float, step: float, where: str = "simulation") -> int:
    """Number of exchange steps; refuses a stop time that is not a whole multiple of the step."""
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"{where}: step must be a positive number of seconds, not {step}")
    ratio = stop_time / step
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"{where}: stop_time {stop_time:g} s is not a whole multiple of the step {step:g} s")
    return n


@dataclass
class _Wiring:
    """Where one component's connected inputs come from, and the noise added to them."""

    component: Component
    inputs: IOBlock
    gather: np.ndarray  # indices into the master's output vector, one per input
    noise: np.ndarray | None = None  # (n_steps + 1, n_inputs), zero columns where no noise


@dataclass
class CoSimulation:
    """A configured co-simulation: components, connections, noise, exchange step, coupling order.

    ``order`` is the stepping order (Gauss-Seidel) and the component order everywhere else.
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

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm '{self.algorithm}' is not one of {ALGORITHMS}")
        self.n_steps = whole_steps(self.stop_time - self.start_time, self.step)
        check_connections(self.components, self.connections)
        self.order = list(self.order or self.components)
        if sorted(self.order) != sorted(self.components):
            raise ValueError(f"order {self.order} must list each component once: {list(self.components)}")
        self._prepare()

    # ------------------------------------------------------------------ setup
    def _prepare(self) -> None:
        comps = [self.components[n] for n in self.order]
        out_names = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Real"]
        bool_names = [(c.name, v) for c in comps for v in c.names("output") if c.variables[v].type == "Boolean"]
        self.y = np.zeros(len(out_names))
        self.yb = np.zeros(len(bool_names), dtype=np.int32)
        self.out_columns = [f"{i}.{v}" for i, v in out_names] + [f"{i}.{v}" for i, v in bool_names]
        position = {name: k for k, name in enumerate(out_names)}
        self._outputs: list[IOBlock] = []
        offset = boffset = 0
        for c in comps:
            names = [v for i, v in out_names if i == c.name]
            self._outputs.append(IOBlock(c, names, "Real", self.y[offset:offset + len(names)]))
            offset += len(names)
            bnames = [v for i, v in bool_names if i == c.name]
            if bnames:
                self._outputs.append(IOBlock(c, bnames, "Boolean", self.yb[boffset:boffset + len(bnames)]))
                boffset += len(bnames)
        source = {(k.dst, k.dst_var): k for k in self.connections}
        in_names = [(c.name, v) for c in comps for v in c.names("input") if (c.name, v) in source]
        for inst, var in in_names:
            conn = source[(inst, var)]
            if self.components[conn.src].variables[conn.src_var].type != "Real":
                raise ValueError(f"connection {conn}: only Real connections are supported")
        self.u = np.zeros(len(in_names))
        self.in_columns = [f"{i}.{v}" for i, v in in_names]
        self._wiring: dict[str, _Wiring] = {}
        offset = 0
        for c in comps:
            names = [v for i, v in in_names if i == c.name]
            if not names:
                continue
            gather = np.array([position[(source[(c.name, v)].src, source[(c.name, v)].src_var)] for v in names],
                              dtype=np.intp)
            self._wiring[c.name] = _Wiring(c, IOBlock(c, names, "Real", self.u[offset:offset + len(names)]), gather)
            offset += len(names)
        self._gather_all = np.array([position[(source[key].src, source[key].src_var)] for key in in_names],
                                    dtype=np.intp)
        self._noise_all: np.ndarray | None = None
        self.noise_columns: dict[str, np.ndarray] = {}
        for stream, spec in enumerate(self.noise):
            for inst, var in spec.targets:
                if (inst, var) not in source:
                    raise NoiseSpecError(f"noise on {inst}.{var}: that input is not fed by a connection")
            values = generate(spec, self.step, self.n_steps + 1, stream)
            for j, (inst, var) in enumerate(spec.targets):
                wiring = self._wiring[inst]
                if wiring.noise is None:
                    wiring.noise = np.zeros((self.n_steps + 1, len(wiring.inputs.names)))
                wiring.noise[:, wiring.inputs.names.index(var)] += values[:, j]
                if self._noise_all is None:
                    self._noise_all = np.zeros((self.n_steps + 1, len(in_names)))
                self._noise_all[:, in_names.index((inst, var))] += values[:, j]
                self.noise_columns[f"noise.{inst}.{var}"] = values[:, j]

    # ------------------------------------------------------------------ loop pieces
    def _transfer(self, name: str, k: int) -> None:
        w = self._wiring.get(name)
        if w is None:
            return
        np.take(self.y, w.gather, out=w.inputs.values)
        if w.noise is not None:
            w.inputs.values += w.noise[k]
        status = w.inputs.set()
        if status > 1:
            w.component.check(status, "fmi2SetReal")

    def _read(self, blocks: list[IOBlock]) -> None:
        for block in blocks:
            status = block.get()
            if status > 1:
                block.component.check(status, "fmi2GetReal" if block.type == "Real" else "fmi2GetBoolean")

    def initialize(self) -> None:
        """Initialize every component and propagate the connections until feedthrough chains are consistent."""
        for name in self.order:
            self.components[name].initialize(self.start_time, self.stop_time)
        self._read(self._outputs)
        for _ in range(len(self.order)):
            for name in self.order:
                self._transfer(name, 0)
            self._read(self._outputs)

    def _record(self, rec: Recorder, row: int, k: int) -> None:
        """Row ``row``: outputs at t_k and, for every input, the value on its connection at t_k."""
        y = self.y
        rec.time[row] = self.start_time + k * self.step
        rec.outputs[row, : len(y)] = y
        if len(self.yb):
            rec.outputs[row, len(y):] = self.yb
        inputs = rec.inputs[row]
        np.take(y, self._gather_all, out=inputs)
        if self._noise_all is not None:
            inputs += self._noise_all[k]
        rec.rows = row + 1

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 1000,
            should_stop: Callable[[], bool] | None = None) -> Results:
        """Run from start_time to stop_time; always returns the results recorded so far, with a status.

        ``progress(k, n_steps)`` is called every ``progress_every`` steps; ``should_stop()`` is polled there
        too. A component failure, a non-finite output, or an interruption ends the run with status
        ``failed`` or ``interrupted`` instead of raising.
        """
        rec = Recorder(self.out_columns, self.in_columns, self.n_steps, self.record_every)
        H, t0, n, every = self.step, self.start_time, self.n_steps, self.record_every
        status, reason, failure_time = "completed", "", None
        order = [self.components[name] for name in self.order]
        seq = [(c, [b for b in self._outputs if b.component is c]) for c in order]
        y = self.y
        wall = _time.perf_counter()
        k = 0
        try:
            jacobi = self.algorithm == "jacobi"
            for k in range(n):
                if k % every == 0:
                    self._record(rec, k // every, k)
                    if not np.isfinite(y).all():
                        bad = [self.out_columns[i] for i in np.flatnonzero(~np.isfinite(y))]
                        raise ComponentError(bad[0].split(".")[0], "output", 3,
                                             f"non-finite output(s) {', '.join(bad)}")
                t = t0 + k * H
                if jacobi:
                    for c in order:
                        self._transfer(c.name, k)
                    for c in order:
                        st = c.do_step(t, H)
                        if st > 1:
                            c.check(st, "fmi2DoStep")
                    self._read(self._outputs)
                else:
                    for c, blocks in seq:
                        self._transfer(c.name, k)
                        st = c.do_step(t, H)
                        if st > 1:
                            c.check(st, "fmi2DoStep")
                        self._read(blocks)
                if progress is not None and (k + 1) % progress_every == 0:
                    progress(k + 1, n)
                    if should_stop is not None and should_stop():
                        k += 1
                        raise RunInterrupted("stop requested")
            k = n
            if n % every == 0:
                self._record(rec, n // every, n)
        except ComponentError as exc:
            status, reason, failure_time = "failed", str(exc), t0 + k * H
        except RunInterrupted:  # between two steps: the state at t_k is complete and worth its row
            status, reason, failure_time = "interrupted", "stop requested (SIGTERM)", t0 + k * H
            if k % every == 0:
                self._record(rec, k // every, k)
        except KeyboardInterrupt:  # anywhere, possibly mid-step: keep the rows completed before it
            status, reason, failure_time = "interrupted", "interrupted by the user (Ctrl-C)", t0 + k * H
        self.wall_time = _time.perf_counter() - wall
        results = rec.results(self.noise_columns, status, reason, failure_time)
        results.info["wall_time"] = self.wall_time
        results.info["steps_done"] = k
        return results

    def close(self) -> None:
        for c in self.components.values():
            c.close()
