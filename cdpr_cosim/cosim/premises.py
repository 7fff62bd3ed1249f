"""What a component's configuration assumes of its coupling, checked wherever a co-simulation is assembled.

The sway-damping law's on-line identification (a controller FMU with ``identify_count`` > 0) fits its model to
samples (state, command, next state): it assumes that the command it computed from the state at t_k is what
acted on the plant over [t_k, t_k+1], unchanged. That holds only with Gauss-Seidel coupling (in either order of
the controller and the plant: stepped first, the controller answers the state at t_k; stepped after the
plant, it answered that state at the end of the step before) and with every input it reads or feeds held
over the step (no extrapolation). Jacobi's one-step delay and an extrapolated input both break it, and corrupt the model
silently (measured: the exact model ended 0.41 mm off instead of 2.4e-5 mm under linear extrapolation).
:func:`check_premises` is called by :class:`~cdpr_cosim.cosim.algorithm.CoSimulation` itself, so a scenario, a
command-line override and an SSP package meet the same rule.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

#: a parameter that, when > 0, says the component identifies its model from what its commands did
IDENTIFY_PARAMETER = "identify_count"


def _identifying(components: Mapping) -> list[str]:
    names = []
    for name, comp in components.items():
        if IDENTIFY_PARAMETER in getattr(comp, "variables", {}):
            value = comp.configured(IDENTIFY_PARAMETER)
            if value is not None and value > 0:
                names.append(name)
    return names


def check_premises(components: Mapping, connections: Sequence, algorithm: str,
                   extrapolation: Mapping[tuple[str, str], int]) -> None:
    """Refuse (ValueError, one line) a coupling that a component's configuration cannot work under."""
    for name in _identifying(components):
        what = f"{name}.{IDENTIFY_PARAMETER} = {components[name].configured(IDENTIFY_PARAMETER):g} (on-line " \
               "identification)"
        if algorithm != "gauss-seidel":
            raise ValueError(f"{what} needs algorithm \"gauss-seidel\": it takes the command it computes for a "
                             f"state to act over the step from it, and {algorithm}'s one-step delay breaks that")
        for conn in connections:
            if name not in (conn.src, conn.dst):
                continue
            if extrapolation.get((conn.dst, conn.dst_var), 0) != 0:
                raise ValueError(f"{what} needs its inputs and the inputs it feeds held over the step: "
                                 f"{conn.dst}.{conn.dst_var} is extrapolated (use extrapolation \"hold\")")
