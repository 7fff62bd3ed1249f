"""Export one of the project's FMUs as a standalone archive for other tools (FMI 2.0 or FMI 3.0).

``export_fmu("cdpr_plant", "plant.fmu", "3.0", {"mass": 35})`` builds the FMU with the given values baked
in as start values (geometry values also move the static-equilibrium start values: initial pose and
tensions), and adds what an importing tool's user needs to read it:

- ``sources/``: everything needed to rebuild the binary (``sources/buildDescription.xml`` for FMI 3.0);
- ``documentation/index.html``: the interface table (name, type, causality, variability, unit, start,
  description), the conventions (R = Rz Ry Rx, the combined centre of mass as reference point, gravity
  along -z) and the geometry baked in.

Before anything is built the variable table is checked: every variable has a description and every Real a
unit (dimensionless ones use ``"1"``; Booleans have none, as FMI has no unit for them).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from cdpr_cosim.fmu.build import (
    FMI_VERSIONS,
    BuildError,
    binary_platform,
    compile_binary,
    load_spec,
    resolve_starts,
    stage_version,
    zip_dir,
)
from cdpr_cosim.fmu.catalog import SOURCE_DIRS
from cdpr_cosim.fmu.docs import documentation_html
from cdpr_cosim.fmu.variables import ModelSpec


class ExportError(BuildError):
    """A refused export request (unknown parameter, not a number, an output ...): one line, exit status 2
    (a :class:`~cdpr_cosim.errors.UserError`, through :class:`BuildError`)."""


def interface_problems(spec: ModelSpec) -> list[str]:
    """What an exported model description would lack: a variable without description, a Real without unit."""
    problems = []
    for var in spec.variables:
        if not var.description.strip():
            problems.append(f"{spec.model_identifier}: variable '{var.name}' has no description")
        if var.type == "Real" and not var.unit:
            problems.append(f"{spec.model_identifier}: Real variable '{var.name}' has no unit (use \"1\" if "
                            "dimensionless)")
    return problems


def _named_values() -> dict[tuple[str, str], dict[str, float]]:
    """Parameters that also take a name: (FMU, variable) -> {name: value}."""
    from cdpr_cosim.model.sway_damping import LAW_CODES

    return {("cdpr_controller", "law"): dict(LAW_CODES)}


def parse_params(items: Iterable[str], name: str) -> dict[str, float]:
    """``["mass=35", "anchor[1].z=3.2"]`` -> ``{"mass": 35.0, ...}``, checked against FMU ``name``'s table.

    Names are the FMI 2.0 scalar names (for FMI 3.0 the same names address array elements). Only parameters
    and inputs take values; each value must be a finite number (Booleans: 0/1/true/false), or for the
    controller's ``law`` its name (``law=sway-damping``, ``law=paper``).
    """
    spec = load_spec(name)
    variables = spec.by_name()
    out: dict[str, float] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise ExportError(f"--param '{item}': expected NAME=VALUE")
        var = variables.get(key)
        if var is None:
            raise ExportError(f"--param {key}: {name} has no variable '{key}'")
        if var.causality not in ("parameter", "input"):
            raise ExportError(f"--param {key}: '{key}' is an {var.causality} of {name}; only parameters and "
                              "inputs take values")
        if var.type == "Boolean" and text.lower() in ("true", "false"):
            out[key] = 1.0 if text.lower() == "true" else 0.0
            continue
        named = _named_values().get((name, key))
        if named is not None and text in named:
            out[key] = named[text]
            continue
        try:
            value = float(text)
        except ValueError:
            choices = f" (or one of {', '.join(named)})" if named is not None else ""
            raise ExportError(f"--param {key}: '{text}' is not a number{choices}") from None
        if not math.isfinite(value):
            raise ExportError(f"--param {key}: {text} is not a finite number")
        if var.min is not None and value < var.min:
            raise ExportError(f"--param {key}: {value:g} is below the minimum {var.min:g}")
        if var.max is not None and value > var.max:
            raise ExportError(f"--param {key}: {value:g} is above the maximum {var.max:g}")
        out[key] = value
    return out


def export_fmu(name: str, out: Path, fmi_version: str = "2.0", overrides: Mapping[str, float] | None = None) -> Path:
    """Build FMU ``name`` as a standalone archive ``out`` (see the module docstring); returns ``out``."""
    if name not in SOURCE_DIRS:
        raise ExportError(f"unknown FMU '{name}'; known: {', '.join(SOURCE_DIRS)}")
    if fmi_version not in FMI_VERSIONS:
        raise ExportError(f"--fmi {fmi_version}: not one of {', '.join(FMI_VERSIONS)}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ExportError(f"--out {out}: an FMU file name must end in .fmu")
    spec = load_spec(name)
    problems = interface_problems(spec)
    if problems:
        raise ExportError(problems[0])
    overrides = dict(overrides or {})
    try:
        starts = resolve_starts(spec, overrides)
    except BuildError:
        raise
    except ValueError as exc:  # an impossible geometry, or no static equilibrium with it
        raise ExportError(f"{name}: {', '.join(overrides) or 'defaults'}: {exc}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        unzipped = Path(tmp) / "fmu"
        stage_version(spec, starts, unzipped, fmi_version)
        docs = unzipped / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(documentation_html(spec, starts, fmi_version, overrides))
        compile_binary(unzipped, spec.model_identifier, binary_platform(fmi_version))
        zip_dir(unzipped, out)
    return out
