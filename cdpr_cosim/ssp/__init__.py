"""SSP 1.0 packages: reading one as a system (:mod:`.read`), running it (:mod:`.run`), writing a scenario's
closed loop as one (:mod:`.write`)."""
