"""The system a run instantiates: its description as data (:mod:`.description`: instances, connections,
noise) and how a scenario's robot becomes one (:mod:`.robot_loop`: the plant, trajectory and controller with
their start values, and any further instances the scenario declares)."""
