"""Analysis tools beyond the paper, on the NumPy reference model (the same physics as the FMUs):

* :mod:`~cdpr_cosim.analysis.workspace` - the static equilibrium workspace on an (x, y) grid;
* :mod:`~cdpr_cosim.analysis.zero_dynamics` - the internal (sway) dynamics under the linearizing control;
* :mod:`~cdpr_cosim.analysis.interference` - condition number, tension margins and cable-cable distances
  along a recorded run;
* :mod:`~cdpr_cosim.analysis.robustness` - a study of model errors between controller and plant;
* :mod:`~cdpr_cosim.analysis.shaping` - input shaping of the reference against the residual sway.
"""
