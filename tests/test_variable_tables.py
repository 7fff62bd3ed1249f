"""The variable tables' model keys: ``input_hook`` says whether a model file defines ``model_input_set``,
``state_hook`` whether it defines ``model_state_hook`` (only the test double tests/fmus/faulty)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cdpr_cosim.fmu.build import fmus_root, load_spec
from cdpr_cosim.fmu.c_header import c_header
from cdpr_cosim.fmu.catalog import SOURCE_DIRS
from cdpr_cosim.fmu.variables import VariableTableError, load_table

DEFINITION = re.compile(r"^void model_input_set\(", re.MULTILINE)
STATE_HOOK = re.compile(r"^ModelStatus model_state_hook\(", re.MULTILINE)
FAULTY = Path(__file__).resolve().parent / "fmus" / "faulty" / "variables.toml"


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
    hooks = sum(len(STATE_HOOK.findall(f.read_text())) for f in _model_files(name) if f.suffix == ".c")
    assert hooks == 0 and not spec.state_hook and "#define MODEL_HAS_STATE_HOOK 0" in header


def test_only_the_test_double_has_the_state_hook() -> None:
    """tests/fmus/faulty refuses its FMU state through model_state_hook (fault modes 9 and 10): its table says
    so, its model file defines the function once, its header tells the wrapper to call it."""
    spec = load_table(FAULTY)
    source = (FAULTY.parent / "cdpr_faulty.c").read_text()
    assert spec.state_hook and len(STATE_HOOK.findall(source)) == 1
    assert "#define MODEL_HAS_STATE_HOOK 1" in c_header(spec, {}, "{guid}")


def test_the_plants_have_the_hook() -> None:
    assert load_spec("cdpr_plant").input_hook and load_spec("cdpr_plant_elastic").input_hook
    assert not load_spec("cdpr_winch").input_hook


@pytest.mark.parametrize("key", ["input_hook", "state_hook"])
def test_a_hook_key_must_be_a_boolean(tmp_path: Path, key: str) -> None:
    source = fmus_root() / SOURCE_DIRS["cdpr_winch"] / "variables.toml"
    text = source.read_text().replace('model_identifier = "cdpr_winch"',
                                      f'model_identifier = "cdpr_winch"\n{key} = "yes"', 1)
    table = tmp_path / "variables.toml"
    table.write_text(text)
    with pytest.raises(VariableTableError, match=rf"variables.toml: '{key}' must be true or false, got 'yes'"):
        load_table(table)
