"""Analysis tools beyond the paper, on the NumPy reference model (the same physics as the FMUs):

* :mod:`~cdpr_cosim.analysis.workspace` - the static equilibrium workspace on an (x, y) grid;
* :mod:`~cdpr_cosim.analysis.zero_dynamics` - the internal (sway) dynamics under the linearizing control;
* :mod:`~cdpr_cosim.analysis.interference` - condition number, tension margins and cable-cable distances
  along a recorded run;
* :mod:`~cdpr_cosim.analysis.robustness` - a study of model errors between controller and plant;
* :mod:`~cdpr_cosim.analysis.shaping` - input shaping of the reference against the residual sway;
* :mod:`~cdpr_cosim.analysis.exact` - the exchange-step map of the sampled loop (Gauss-Seidel, Jacobi), its
  fixed point and Jacobian: spectral radius, growth per second and modes at exchange step H;
* :mod:`~cdpr_cosim.analysis.identify` - the same modes identified from impulse responses (ERA), for any
  experiment (a master injecting impulses into connections, or the NumPy loop);
* :mod:`~cdpr_cosim.analysis.equilibria` - every static equilibrium at a set point with the stability of the
  zero dynamics there (:mod:`~cdpr_cosim.analysis.modes` describes modes, :mod:`~cdpr_cosim.analysis.stability`
  holds the ``stability`` and ``equilibria`` verbs).
"""
