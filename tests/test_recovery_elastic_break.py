"""cable_broken[i] on the elastic-cable plant (fmus/plant_elastic), like the rigid plant's: all four
broken at rest is a free fall z0 - g t^2 / 2 (exact under RK4); one broken while running keeps the energy of the
platform and the remaining cables (the NumPy reference's, without cable i) to RK4's order, and it pulls nothing
from the break on; a tunable set while running; a value other than 0 or 1 refused with a message."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FMI2_ERROR, STATE_NAMES, extracted_fmu

from cdpr_cosim.model import elastic as el
from cdpr_cosim.model.dynamics import cable_lengths
from cdpr_cosim.model.geometry import preset

N = 4
REST = tuple(f"rest_length[{i}]" for i in range(1, N + 1))
TENSION = tuple(f"tension[{i}]" for i in range(1, N + 1))
DAMP = tuple(f"damping[{i}]" for i in range(1, N + 1))
BROKEN = tuple(f"cable_broken[{i}]" for i in range(1, N + 1))
GEOM = preset()


@pytest.fixture
def make(tmp_path_factory: pytest.TempPathFactory, instances):  # noqa: ANN001
    """Instances of cdpr_plant_elastic (one archive extracted per test)."""
    fmu = extracted_fmu("cdpr_plant_elastic", tmp_path_factory)
    return lambda name="elastic": instances(fmu, name=name)


def test_every_cable_broken_is_a_free_fall(make) -> None:
    h = 1e-3
    inst = make().initialize(dict.fromkeys(BROKEN, 1.0))
    z0 = inst.get(["z"])[0]
    for k in range(500):
        t = k * h
        assert abs(inst.get(["z"])[0] - (z0 - GEOM.g * t * t / 2)) < 1e-12
        assert np.all(inst.get(TENSION) == 0.0)
        inst.step(t, h)
    assert inst.get(["z"])[0] < z0 - 1.0  # it fell (1.2 m in 0.5 s)


def test_one_cable_broken_while_running_keeps_the_energy_of_the_rest(make) -> None:
    """D = 0, rest lengths held; cable 3 breaks at 0.2 s (its elastic energy leaves with it). From then on the
    platform's energy plus the three remaining cables' elastic energy stays constant to RK4's order (order > 3.5
    between halvings of the substep), and cable 3 pulls nothing."""
    cables3 = el.Cables.uniform(3, 1e6, 0.0)
    keep = [0, 1, 3]
    h = 0.01
    drift = {}
    for n in (8, 16, 32):
        inst = make(name=f"e{n}").initialize({**dict.fromkeys(DAMP, 0.0), "x0": 1.0001, "z0": 1.00005,
                                              "integrator_step": h / n})
        l0 = inst.get(REST)
        energies = []
        for k in range(120):
            if k == 20:
                inst.set({"cable_broken[3]": 1.0})  # a tunable parameter set in step mode
            if k >= 20:
                s = inst.get(STATE_NAMES)
                kinetic_potential = el.total_energy(GEOM, el.Cables.uniform(N, 0.0, 0.0), s, l0)
                stretch = el.elastic_energy(cables3, cable_lengths(GEOM, s[:6])[keep], l0[keep])
                energies.append(kinetic_potential + stretch)
                assert inst.get(TENSION)[2] == 0.0
            inst.step(k * h, h)
        drift[h / n] = max(abs(e - energies[0]) for e in energies)
        moved = abs(inst.get(["z"])[0] - 1.00005)
    steps = sorted(drift, reverse=True)
    orders = [np.log2(drift[a] / drift[b]) for a, b in zip(steps, steps[1:], strict=False)]
    print(f"\nenergy drift after the break: {drift}, orders {orders}, moved {moved:.3g} m")
    assert moved > 1e-3  # the break moved the platform (1.7 mm in 1 s: not a vacuous balance)
    assert all(o > 3.5 for o in orders), (drift, orders)


def test_a_bad_cable_broken_value_is_refused_with_a_message(make) -> None:
    inst = make().initialize()
    inst.set({"cable_broken[2]": 0.5})
    assert inst.do_step_status(0.0, 1e-3) == FMI2_ERROR
    assert any("'cable_broken[2]' = 0.5 must be 0 or 1" in m for m in inst.messages())
