"""Thin Hydra entry points, one per stage; the work is done in :mod:`sapling_jax`."""
