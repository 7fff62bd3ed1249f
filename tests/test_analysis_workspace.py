"""Static equilibrium workspace: docs/model.md's finding (radial: nothing feasible on x = y; crossed: the paper's
path is feasible) and agreement of the vectorized grid solver with cdpr_cosim.model.equilibrium."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_cosim.analysis.workspace import equilibria, workspace
from cdpr_cosim.model.equilibrium import static_equilibrium
from cdpr_cosim.model.geometry import preset


def test_radial_has_no_feasible_equilibrium_on_the_diagonal_except_the_centre() -> None:
    s = np.array([0.6, 0.9, 1.2, 1.5, 1.8, 2.1, 2.3, 2.7, 3.0, 3.5, 4.0])
    pts = np.array([(v, v, z) for z in (1.0, 1.25, 1.5) for v in s])
    eq = equilibria(preset("radial"), pts)
    assert not eq.feasible.any()
    centre = equilibria(preset("radial"), np.array([[2.5, 2.5, 1.25]]))
    assert centre.feasible[0]  # the one level equilibrium on x = y (non-unique tensions)


def test_crossed_paper_path_is_inside_the_feasible_region() -> None:
    u = np.linspace(0.0, 1.0, 21)
    pts = np.column_stack((1.0 + u, 1.0 + u, 1.0 + 0.5 * u))
    eq = equilibria(preset("crossed"), pts)
    assert eq.feasible.all()
    assert eq.tension_margin.min() > 50.0  # docs/model.md: tensions within roughly 55..340 N
    assert np.degrees(np.abs(eq.pose[:, 3:5])).max() < 12.5
    assert np.all(eq.condition_number > 1.0) and np.all(np.isfinite(eq.condition_number))


@pytest.mark.parametrize("name", ["crossed", "radial"])
def test_grid_agrees_with_the_reference_solver(name: str) -> None:
    geom = preset(name)
    ws = workspace(geom, z=1.25, spacing=0.5, margin=0.25)
    assert ws.feasible.shape == (len(ws.ys), len(ws.xs)) == (10, 10)
    for j in range(0, 10, 2):
        for i in range(0, 10, 3):
            ref = static_equilibrium(geom, ws.xs[i], ws.ys[j], 1.25)
            assert ref.feasible == ws.feasible[j, i], (ws.xs[i], ws.ys[j])
            if ref.feasible:
                np.testing.assert_allclose(ws.tensions[j, i], ref.tensions, rtol=1e-6, atol=1e-6)
    feasible_margin = ws.tension_margin[ws.feasible]
    assert np.all(feasible_margin >= 0.0)
    assert 0.0 < ws.feasible_fraction < 1.0
