"""The project's FMUs: which instance of the closed loop each one is, its FMU name, its source directory.

One instance per FMU: ``plant`` is ``cdpr_plant``, ``controller`` is ``cdpr_controller``, ``trajectory`` is
``cdpr_trajectory``. The instance names are those of a scenario (``[fmus]``, ``"plant.tension[1]"``), the
prefixes of the results' columns, the targets of ``cdpr-cosim export``, and the FMUs' source directories
under ``fmus/``; the FMU name is the model identifier (the binary's and the archive's name).
"""

from __future__ import annotations

__all__ = ["FMU_NAMES", "INSTANCES", "SOURCE_DIRS"]

#: instance -> FMU name (model identifier)
FMU_NAMES: dict[str, str] = {"plant": "cdpr_plant", "controller": "cdpr_controller", "trajectory": "cdpr_trajectory"}
#: the instance names, in the order of :data:`FMU_NAMES`
INSTANCES: tuple[str, ...] = tuple(FMU_NAMES)
#: FMU name -> its source directory under fmus/ (the instance's name)
SOURCE_DIRS: dict[str, str] = {name: instance for instance, name in FMU_NAMES.items()}
