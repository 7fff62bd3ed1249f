"""Scenario files: the schema (:mod:`.schema`), the reader and its checks (:mod:`.parse`), one module per
section (:mod:`.coupling`, :mod:`.trajectory`, :mod:`.identify`, :mod:`.ssp_section`), the bounds of every
number (:mod:`.bounds`), the shared value checks (:mod:`.validation`) and the robot files they name
(:mod:`.robot`). Nothing in this package builds or runs anything."""
