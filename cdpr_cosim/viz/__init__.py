"""Seeing runs: the 3D scene of the robot (:mod:`.scene`), animations (:mod:`.animate`) and the HTML reports of
runs and sweeps (:mod:`.report`); the ``animate`` and ``report`` verbs of the command line (:mod:`.cli`)."""
