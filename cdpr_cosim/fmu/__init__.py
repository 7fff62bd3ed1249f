"""Build the project's FMUs: variable tables -> modelDescription.xml + C header -> compiled archives."""

from cdpr_cosim.fmu.build import BuildError, build_all, build_fmu, fmu_path

__all__ = ["BuildError", "build_all", "build_fmu", "fmu_path"]
