"""The project's FMUs: which instance of the closed loop each one is, its FMU name, its source directory.

One instance per FMU: ``plant`` is ``cdpr_plant``, ``controller`` is ``cdpr_controller``, ``trajectory`` is
``cdpr_trajectory``. The instance names are those of a scenario (``[fmus]``, ``"plant.tension[1]"``), the
prefixes of the results' columns, the targets of ``cdpr-cosim export``, and the FMUs' source directories
under ``fmus/``; the FMU name is the model identifier (the binary's and the archive's name).

Further FMUs that are no instance of the default closed loop (:data:`FMU_NAMES` and :data:`INSTANCES` stay the
FURTHER_FMUS: dict[str, str] = {"winch": "cdpr_winch", "drive": "cdpr_drive", "plant_elastic": "cdpr_plant_elastic",
                                "sensors": "cdpr_sensors", "estimator": "cdpr_estimator"}
"""

from __future__ import annotations

__all__ = ["EXPORT_TARGETS", "FMU_NAMES", "FURTHER_FMUS", "INSTANCES", "SOURCE_DIRS"]

#: instance -> FMU name (model identifier)
FMU_NAMES: dict[str, str] = {"plant": "cdpr_plant", "controller": "cdpr_controller", "trajectory": "cdpr_trajectory"}
#: the instance names, in the order of :data:`FMU_NAMES`
INSTANCES: tuple[str, ...] = tuple(FMU_NAMES)
#: FMUs outside the default closed loop: export target (= source directory) -> FMU name
FURTHER_FMUS: dict[str, str] = {"winch": "cdpr_winch", "drive": "cdpr_drive", "plant_elastic": "cdpr_plant_elastic",
                                "sensors": "cdpr_sensors", "estimator": "cdpr_estimator",
                                # the quarter-car's two masses (a two-FMU oscillator with a closed form)
                                "quarter_chassis": "cdpr_quarter_chassis", "quarter_wheel": "cdpr_quarter_wheel"}
#: every ``cdpr-cosim export`` target naming an FMU -> FMU name: the loop's instances, then the further FMUs
EXPORT_TARGETS: dict[str, str] = {**FMU_NAMES, **FURTHER_FMUS}
#: FMU name -> its source directory under fmus/ (the instance's or export target's name)
SOURCE_DIRS: dict[str, str] = {name: target for target, name in EXPORT_TARGETS.items()}
