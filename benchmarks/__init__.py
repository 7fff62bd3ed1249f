"""The performance benchmarks (``run.py``, ``sweep_efficiency.py``) and the modules they share."""
