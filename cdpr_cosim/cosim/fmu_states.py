"""Saving and restoring every component's FMU state around a macro step (``[run] step_control`` with
``method = "error"``: :mod:`.adaptive`, and its loop in C, :mod:`.native_adaptive`).

A component whose ``get_state`` and ``set_state`` are the standard FMI 2.0 or 3.0 ones
(:class:`~.component.Fmi2Instance`, :class:`~.component3.Fmi3Variables`) is saved and restored through its
fmi2GetFMUstate / fmi3GetFMUState and fmi2SetFMUstate / fmi3SetFMUState directly (:func:`state_functions`):
bound once in Python (:class:`SavedStates`), or called from C by address. Any other component (one whose class
overrides them) is saved through its own methods, and only by the Python loop.
"""

from __future__ import annotations

import ctypes

from cdpr_cosim.cosim.component import Fmi2Instance
from cdpr_cosim.cosim.component3 import Fmi3Variables

__all__ = ["STATE_FUNCTIONS", "SavedStates", "state_functions"]

#: the FMI functions (get, set) behind the standard get_state and set_state of each FMI version's instances
STATE_FUNCTIONS = {Fmi2Instance: ("fmi2GetFMUstate", "fmi2SetFMUstate"),
                   Fmi3Variables: ("fmi3GetFMUState", "fmi3SetFMUState")}


def state_functions(component: object) -> tuple[str, str] | None:
    """The names of the FMI get-state and set-state functions ``component``'s ``get_state`` and ``set_state``
    call with nothing else (its dll's, on its instance handle), or None when its class overrides either."""
    cls = type(component)
    for base, names in STATE_FUNCTIONS.items():
        if getattr(cls, "get_state", None) is base.get_state and getattr(cls, "set_state", None) is base.set_state:
            return names
    return None


class SavedStates:
    """Every component's FMU state in one buffer each, reused over the run (``error``: saved before every step,
    restored after a rejected one). A component with the standard FMI 2.0 or 3.0 state functions
    (:func:`state_functions`) is saved by its fmi2GetFMUstate / fmi3GetFMUState bound once (the function, the
    instance handle, the buffer's pointer), the same call without the wrapper's per-call work; any other
    through its ``get_state``."""

    def __init__(self, components: list) -> None:
        self.states = [(c, ctypes.c_void_p()) for c in components]
        self.bound = []
        self.other = []
        for c, state in self.states:
            names = state_functions(c)
            if names is None:
                self.other.append((c, state))
            else:
                self.bound.append((getattr(c.dll, names[0]), c.handle, ctypes.byref(state), c, names[0]))

    def save(self) -> None:
        """Every component's state into its buffer; ComponentError when one refuses."""
        for function, handle, ref, c, name in self.bound:
            status = function(handle, ref)
            if status > 1:
                c.check(status, name)
        for c, state in self.other:
            c.get_state(state)

    def restore(self) -> None:
        """Every component back to its saved state."""
        for c, state in self.states:
            c.set_state(state)

    def free(self) -> None:
        for c, state in self.states:
            c.free_state(state)
