"""Puma560 FTC: a fault-tolerant-control benchmark for the PUMA 560 (MuJoCo + Gymnasium).

One import package over the repository's folders (``pyproject.toml`` maps them):

* :mod:`puma560.envs` (``envs/``): the envs, faults, disturbances and sensors;
* :mod:`puma560.controllers` (``controllers/``): the paper's laws as SB3 policies;
* :mod:`puma560.benchmarks` (``benchmarks/``): the ``puma560`` command, reports and RL;
* ``puma560/models`` (``models/``): the MJCF model and the shipped RL policies (package data).

``import puma560`` registers the env ids, so both spellings work from any directory::

    >>> import gymnasium as gym
    >>> env = gym.make("puma560:Puma560Fault-v0")   # imports puma560 first
    >>> env.observation_space.shape
    (15,)
"""

from importlib.metadata import PackageNotFoundError, version

from . import envs  # noqa: F401  (registers Puma560-v0 and Puma560Fault-v0)

try:
    __version__ = version("puma560-ftc")
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["envs", "__version__"]
