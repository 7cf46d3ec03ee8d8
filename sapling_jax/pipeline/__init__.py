"""Orchestration: the Hydra app wrapper, ``run`` (all levels for a plot), ``demo`` and ``tables``."""
