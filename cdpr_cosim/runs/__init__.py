"""Runs and their files: one run end to end (:mod:`.run`), its run.json (:mod:`.record`), replay
(:mod:`.replay`), the results' formats (:mod:`.results_io`), the output directory (:mod:`.output_dir`), the
summary (:mod:`.metrics`) and the plots (:mod:`.plots`)."""
