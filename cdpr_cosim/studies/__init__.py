"""Studies over many runs: step-size sensitivity sweeps (:mod:`.sweep`), their study files (:mod:`.study`),
per-run metrics (:mod:`.metrics`), executors (:mod:`.executors`: this process, local processes, Dask),
figures (:mod:`.plots`) and reports (:mod:`.report`)."""

from cdpr_cosim.studies.rows import SweepResult
from cdpr_cosim.studies.study import Criteria, Study, StudyError, load_study, parse_study
from cdpr_cosim.studies.sweep import run_sweep

__all__ = ["Criteria", "Study", "StudyError", "SweepResult", "load_study", "parse_study", "run_sweep"]
