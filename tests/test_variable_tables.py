"""The variable tables' model keys: ``input_hook`` says whether a model file defines ``model_input_set``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cdpr_cosim.fmu.build import fmus_root, load_spec
from cdpr_cosim.fmu.c_header import c_header
from cdpr_cosim.fmu.catalog import SOURCE_DIRS
from cdpr_cosim.fmu.variables import VariableTableError, load_table

DEFINITION = re.compile(r"^void model_input_set\(", re.MULTILINE)


def _model_files(name: str) -> list[Path]:
    spec = load_spec(name)
    root = fmus_root()
    return [spec.directory / s for s in spec.sources] + [root / "common" / s for s in spec.common_sources]


@pytest.mark.parametrize("name", sorted(SOURCE_DIRS))
def test_input_hook_matches_the_model_files(name: str) -> None:
    """A table with input_hook = true has exactly one definition of model_input_set among its sources, one
    without has none: the wrapper calls the function exactly where it exists (a mismatch fails to link or
    leaves the function uncalled)."""
    spec = load_spec(name)
    definitions = sum(len(DEFINITION.findall(f.read_text())) for f in _model_files(name) if f.suffix == ".c")
    assert definitions == int(spec.input_hook), (name, definitions, spec.input_hook)
    header = c_header(spec, {}, "{guid}")
    assert f"#define MODEL_HAS_INPUT_HOOK {int(spec.input_hook)}" in header


def test_the_plants_have_the_hook() -> None:
    assert load_spec("cdpr_plant").input_hook and load_spec("cdpr_plant_elastic").input_hook
    assert not load_spec("cdpr_winch").input_hook


def test_input_hook_must_be_a_boolean(tmp_path: Path) -> None:
    source = fmus_root() / SOURCE_DIRS["cdpr_winch"] / "variables.toml"
    text = source.read_text().replace('model_identifier = "cdpr_winch"',
                                      'model_identifier = "cdpr_winch"\ninput_hook = "yes"', 1)
    table = tmp_path / "variables.toml"
    table.write_text(text)
    with pytest.raises(VariableTableError, match=r"variables.toml: 'input_hook' must be true or false, got 'yes'"):
        load_table(table)
