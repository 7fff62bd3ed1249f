"""cdpr-cosim: FMI co-simulation of an under-constrained 4-cable-driven parallel robot.

The plant, the input-output feedback-linearizing controller and the trajectory generator are separate
FMI 2.0 FMUs built from the C99 sources in ``fmus/``; :mod:`cdpr_cosim.cosim` orchestrates them, and
:mod:`cdpr_cosim.model` is an independent NumPy implementation of the same physics.
"""

__version__ = "0.1.0"
