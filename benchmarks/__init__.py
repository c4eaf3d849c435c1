"""Benchmarks, reports, videos, sweeps and RL baselines for the Puma560 FTC envs.

The ``puma560`` console script (:mod:`benchmarks.cli`) is a thin layer over the
functions of this package.
"""
