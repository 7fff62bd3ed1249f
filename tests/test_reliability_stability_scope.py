"""The stability family: `stability` linearizes the single-rate loop with held inputs, and says so in
one line for a scenario whose coupling it does not model (multi-rate components, input extrapolation) instead
of printing the single-rate hold figures as if they were that scenario's."""

from __future__ import annotations

from pathlib import Path

import pytest

from cdpr_cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent
DAMPED = ROOT / "scenarios" / "damped_nominal.toml"


@pytest.mark.parametrize("extra, words", [
    ('component_steps = { controller = 0.01 }', ("[run] component_steps (controller 0.01 s)",)),
    ('extrapolation = "linear"', ('[run] extrapolation = "linear"',)),
])
def test_stability_refuses_a_coupling_it_does_not_model(tmp_path, capsys, extra, words):
    path = tmp_path / "coupled.toml"
    path.write_text(DAMPED.read_text().replace("[run]\n", f"[run]\n{extra}\n", 1))
    assert main(["stability", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "does not model" in err[0], err
    for word in words:
        assert word in err[0], err[0]
    assert not (tmp_path / "out").exists()
