"""The catalogue of bad scenario files the reliability tests and tests/reliability_table.py try.

Each :class:`BadInput` is the text of a scenario file (``{fmu_dir}`` and ``{here}`` are filled in by
:func:`materialize`) and the fragments its one-line refusal must contain: the key (or [[connection]] entry)
at fault and, where there is a fixed set, the allowed values. Every one must be refused by ``cdpr-cosim run``
before anything runs: exit status 2, one line on stderr naming the file, no traceback, no results directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class BadInput:
    id: str
    category: str
    text: str
    fragments: tuple[str, ...]


def _c(category: str, cases: list[tuple[str, str, tuple[str, ...]]]) -> list[BadInput]:
    return [BadInput(i, category, text, fragments) for i, text, fragments in cases]


CASES: list[BadInput] = []

CASES += _c("syntax and unknown keys", [
    ("toml-syntax", "[run\nstep = 1\n", ("not valid TOML",)),
    ("unknown-section", "[runn]\nstep = 0.001\n", ("runn: unknown section", "allowed: run, geometry")),
    ("unknown-run-key", "[run]\nstpe = 0.001\n", ("run.stpe: unknown key", "allowed: name")),
    ("unknown-plant-key", "[plant]\nstart_pose = [1, 1, 1, 0]\n", ("plant.start_pose: unknown key",)),
    ("unknown-limits-key", "[limits]\ntilt = 30\n", ("limits.tilt: unknown key", "tilt_max_deg")),
    ("unknown-model-parameter", "[geometry.parameters]\nmas = 3.0\n", ("geometry.parameters.mas", "allowed:")),
    ("unknown-noise-key", "[[noise]]\ninputs = 'plant.tension'\npower = 1e-3\nsample_time = 1e-3\ncolour = 1\n",
     ("noise[0].colour: unknown key",)),
    ("unknown-connection-key", "[[connection]]\nfrom = 'plant.x'\nto = 'controller.x'\nvia = 1\n",
     ("connection[0].via: unknown key",)),
    ("unknown-fmus-key", "[fmus]\nobserver = 'x.fmu'\n", ("fmus.observer: unknown key", "plant, controller")),
    ("section-not-a-table", "run = 3\n", ("run: expected a table",)),
])

CASES += _c("types", [
    ("step-string", "[run]\nstep = 'fast'\n", ("run.step: expected a number",)),
    ("step-bool", "[run]\nstep = true\n", ("run.step: expected a number",)),
    ("seed-float", "[run]\nseed = 1.5\n", ("run.seed: expected an integer",)),
    ("algorithm-unknown", "[run]\nalgorithm = 'newton'\n",
     ("run.algorithm: 'newton' is not one of", "gauss-seidel", "jacobi")),
    ("engine-unknown", "[run]\nengine = 'gpu'\n", ("run.engine", "auto, native, python")),
    ("on-discard-unknown", "[run]\non_discard = 'ignore'\n", ("run.on_discard", "stop, retry")),
    ("preset-unknown", "[geometry]\npreset = 'triangle'\n", ("geometry.preset", "crossed")),
    ("start-short", "[plant]\nstart = [1.0, 1.0]\n", ("plant.start: expected a list of 4 numbers",)),
    ("start-string-element", "[plant]\nstart = [1.0, 'a', 1.0, 0.0]\n", ("plant.start[1]: expected a number",)),
    ("poles-short", "[controller]\npoles = [-10.0]\n", ("controller.poles: expected a list of 2 numbers",)),
    ("room-not-bool", "[limits]\nroom = 1\n", ("limits.room: expected true or false",)),
    ("stop-on-singular-string", "[limits]\nstop_on_singular = 'yes'\n", ("limits.stop_on_singular",)),
    ("model-parameter-string", "[controller.model]\ng = 'earth'\n", ("controller.model.g: expected a number",)),
    ("name-path", "[run]\nname = '../../etc'\n", ("run.name", "cannot name a results directory")),
    ("noise-inputs-not-endpoint", "[[noise]]\ninputs = 'tension'\npower = 1e-3\nsample_time = 1e-3\n",
     ("noise[0].inputs[0]", "plant, controller, trajectory")),
    ("connection-from-missing", "[[connection]]\nto = 'controller.x'\n", ("connection[0].from: required",)),
])

CASES += _c("ranges and units", [
    ("step-zero", "[run]\nstep = 0.0\n", ("run.step: must be > 0",)),
    ("step-negative", "[run]\nstep = -1e-3\n", ("run.step: must be > 0",)),
    ("step-nan", "[run]\nstep = nan\n", ("run.step", "not a finite number")),
    ("stop-time-inf", "[run]\nstop_time = inf\n", ("run.stop_time", "not a finite number")),
    ("stop-not-multiple", "[run]\nstop_time = 1.0005\nstep = 0.001\n", ("run.step", "not a whole multiple")),
    ("step-longer-than-run", "[run]\nstop_time = 0.001\nstep = 0.01\n", ("run.step", "not a whole multiple")),
    ("too-many-steps", "[run]\nstop_time = 100000.0\nstep = 0.001\n", ("run.stop_time", "at most 10000000")),
    ("too-many-rows", "[run]\nstop_time = 3000.0\nstep = 0.001\n", ("run.record_every", "record_every >= 2")),
    ("record-every-zero", "[run]\nrecord_every = 0\n", ("run.record_every: must be >= 1",)),
    ("min-step-above-step", "[run]\nmin_step = 0.01\n", ("run.min_step", "must be <= run.step")),
    ("retry-native", "[run]\non_discard = 'retry'\nengine = 'native'\n", ("run.engine", "cannot retry")),
    ("integrator-step-tiny", "[plant]\nintegrator_step = 1e-9\n", ("plant.integrator_step", "RK4 steps")),
    ("noise-sample-not-multiple", "[[noise]]\ninputs = 'plant.tension'\npower = 1e-3\nsample_time = 0.0015\n",
     ("noise[0].sample_time", "whole multiple")),
    ("noise-sample-below-step", "[[noise]]\ninputs = 'plant.tension'\npower = 1e-3\nsample_time = 0.0005\n",
     ("noise[0].sample_time", "whole multiple (>= 1)")),
    ("noise-power-negative", "[[noise]]\ninputs = 'plant.tension'\npower = -1.0\nsample_time = 0.001\n",
     ("noise[0].power: must be >= 0",)),
    ("tension-min-above-max", "[controller]\ntension_min = 500.0\ntension_max = 1.0\n",
     ("controller.tension_min", "must be below")),
    ("tension-min-equals-max", "[controller]\ntension_min = 10.0\ntension_max = 10.0\n",
     ("controller.tension_min", "must be below")),
    ("tension-min-negative", "[controller]\ntension_min = -1.0\n", ("controller.tension_min: must be >= 0",)),
    ("condition-number-below-1", "[controller]\nmax_condition_number = 0.5\n",
     ("controller.max_condition_number", ">= 1")),
    ("mass-negative", "[geometry.parameters]\nmass = -3.0\n", ("geometry.parameters.mass: must be > 0",)),
    ("inertia-indefinite", "[geometry.parameters]\n'inertia.xy' = 5.0\n",
     ("geometry.parameters.inertia", "positive definite")),
    ("gravity-negative", "[controller.model]\ng = -9.81\n", ("controller.model.g", "must be >= 0")),
    ("duration-zero", "[trajectory]\nduration = 0\n", ("trajectory.duration: must be > 0",)),
    ("tilt-limit-above-90", "[limits]\ntilt_max_deg = 120\n", ("limits.tilt_max_deg", "(0, 90]")),
    ("tilt-limit-zero", "[limits]\ntilt_max_deg = 0\n", ("limits.tilt_max_deg", "must be > 0")),
    ("start-outside-room", "[plant]\nstart = [7.0, 1.0, 1.0, 0.0]\n", ("plant.start", "outside the room")),
    ("end-below-floor", "[trajectory]\nend = [2.0, 2.0, -1.0, 0.0]\n", ("trajectory.end", "outside the room")),
    ("end-above-ceiling", "[trajectory]\nend = [2.0, 2.0, 3.5, 0.0]\n", ("trajectory.end", "outside the room")),
    ("start-without-equilibrium", "[plant]\nstart = [0.05, 0.05, 2.9, 0.0]\n", ("plant.start",)),
])

CASES += _c("FMU files", [
    ("fmu-missing", "[fmus]\nplant = '/nonexistent/plant.fmu'\n", ("fmus.plant", "does not exist")),
    ("fmu-not-a-zip", "[fmus]\ncontroller = '{here}/garbage.fmu'\n", ("fmus.controller", "not a usable FMU")),
    ("fmu-empty-zip", "[fmus]\ntrajectory = '{here}/empty.fmu'\n", ("fmus.trajectory", "not a usable FMU")),
    ("fmu-wrong-model", "[fmus]\ncontroller = '{fmu_dir}/cdpr_trajectory.fmu'\n",
     ("fmus.controller", "has no variable")),
])

CASES += _c("connections", [
    ("connection-unknown-variable", "[[connection]]\nfrom = 'plant.x'\nto = 'controller.xx'\n",
     ("connection[0]", "controller has no variable 'xx'")),
    ("connection-unknown-output", "[[connection]]\nfrom = 'plant.height'\nto = 'controller.z'\n",
     ("connection[0]", "plant has no variable 'height'")),
    ("connection-to-output", "[[connection]]\nfrom = 'plant.x'\nto = 'trajectory.x_des'\n",
     ("connection[0]", "trajectory.x_des", "not an input")),
    ("connection-from-input", "[[connection]]\nfrom = 'controller.x'\nto = 'plant.tension[1]'\n",
     ("connection[0]", "controller.x", "not an output")),
    ("connection-from-parameter", "[[connection]]\nfrom = 'plant.mass'\nto = 'controller.z'\n",
     ("connection[0]", "plant.mass is a parameter")),
    ("connection-unknown-instance", "[[connection]]\nfrom = 'observer.x'\nto = 'controller.z'\n",
     ("connection[0].from", "plant, controller, trajectory")),
    ("connection-second-entry-bad", "[[connection]]\nfrom = 'plant.x'\nto = 'controller.x'\n\n"
     "[[connection]]\nfrom = 'plant.y'\nto = 'controller.nope'\n", ("connection[1]", "'nope'")),
    ("connection-fed-twice", "[[connection]]\nfrom = 'plant.x'\nto = 'controller.y'\n\n"
     "[[connection]]\nfrom = 'plant.z'\nto = 'controller.y'\n", ("controller.y is fed twice",)),
    ("noise-on-output", "[[noise]]\ninputs = 'plant.x'\npower = 1e-3\nsample_time = 1e-3\n",
     ("noise[0].inputs", "plant.x is not an input")),
    ("noise-unknown-family", "[[noise]]\ninputs = 'plant.force'\npower = 1e-3\nsample_time = 1e-3\n",
     ("noise[0].inputs", "plant has no input 'force'")),
])


def materialize(case: BadInput, directory: Path, fmu_dir: Path) -> Path:
    """Write the case's scenario file (and the broken FMU files it refers to) into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "garbage.fmu").write_bytes(b"this is not a zip archive\n")
    import zipfile

    with zipfile.ZipFile(directory / "empty.fmu", "w"):
        pass
    path = directory / f"{case.id}.toml"
    path.write_text(case.text.replace("{here}", str(directory)).replace("{fmu_dir}", str(fmu_dir)))
    return path


def fmu_dir_for_cases() -> Path:
    """A directory with the project's built FMUs, as the cases' ``{fmu_dir}`` (the cached archives' folder
    holds them under hashed names, so copies are made beside them once)."""
    import shutil

    from cdpr_cosim.cache import cache_dir
    from cdpr_cosim.fmu.build import fmu_path

    out = cache_dir() / "reliability-cases"
    out.mkdir(parents=True, exist_ok=True)
    for name in ("cdpr_plant", "cdpr_controller", "cdpr_trajectory"):
        src = fmu_path(name)
        target = out / f"{name}.fmu"
        if not target.is_file() or target.read_bytes() != src.read_bytes():
            shutil.copyfile(src, target)
    return out


#: the test double's variable table (tests/fmus/faulty/)
FAULTY_TABLE = Path(__file__).resolve().parent / "fmus" / "faulty" / "variables.toml"
FAULT_MODES = {"none": 0, "discard": 1, "error": 2, "fatal": 3, "nan": 4, "inf": 5, "offset": 6, "discard_large": 7,
               "get_error": 8, "get_state_error": 9, "set_state_error": 10}


def faulty_fmu(mode: str, fault_time: float = 0.0, value: float = 0.0, max_step: float = 0.0) -> Path:
    """The cdpr_faulty archive (a trajectory stand-in) with its fault baked into the start values; built by the
    project's build machinery and cached by content hash."""
    from cdpr_cosim.fmu.build import fmu_path_from

    return fmu_path_from(FAULTY_TABLE, {"fault_mode": float(FAULT_MODES[mode]), "fault_time": fault_time,
                                        "fault_value": value, "fault_max_step": max_step})
