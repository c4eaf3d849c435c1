"""Your own controller in every ``puma560`` command: a PD+ law in a few lines.

::

    τ = Kp (q_d − q) + Kd (q̇_d − q̇) + C(q, q̇) q̇ + G(q)

(PD plus the nominal Coriolis, centrifugal and gravity torques; Slotine and Li, *Applied
Nonlinear Control*, 1991, Sec. 9.2).  ``C q̇ + G`` comes from the controller's nominal model
(:class:`controllers.nominal.NominalModel`, the toolbox parameters).

Run it from the repository root (the module is found there)::

    puma560 paper --policies ctc,examples.my_controller:make --params paper --duration 5 --out results/mine
    puma560 sweep --policies pid,examples.my_controller:make --n 4 --duration 5 --out results/mine-sweep
    puma560 video --policies ctc,examples.my_controller:make --duration 5 --out results/mine.mp4
    puma560 run --policy examples.my_controller:make --env Puma560Fault-v0 --duration 5

or from Python, where ``register_controller`` also makes the name ``pd_plus`` known to
:func:`controllers.make_controller` and every command of this process::

    import gymnasium as gym
    from puma560 import controllers  # importing puma560 registers the ids
    import examples.my_controller                    # registers "pd_plus"
    env = gym.make("Puma560Fault-v0")
    policy = controllers.make_controller("pd_plus", env, Kp=4000.0)

The protocol: a :class:`controllers.Controller` subclass with a ``name``, its
``PARAMETERS`` (validated at construction) and ``_compute(q, qd, q_d, qd_d, qdd_d) -> u`` on
``(n_envs, n)`` arrays; ``predict``, batching and resets come from the base class.  Any
object with SB3's ``predict`` works too: ``make`` may return it.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from puma560 import controllers
from puma560.controllers.base import Controller, ParamSpec

__all__ = ["PDPlus", "make"]


@controllers.register_controller
class PDPlus(Controller):
    """PD+ : ``τ = Kp (q_d − q) + Kd (q̇_d − q̇) + C(q, q̇)q̇ + G(q)``.  Signals: ``u0`` (= τ)."""

    name: ClassVar[str] = "pd_plus"
    PARAMETERS: ClassVar[dict[str, ParamSpec]] = {
        "Kp": ParamSpec(2000.0, "gain", "proportional gain, N m/rad"),
        "Kd": ParamSpec(200.0, "gain0", "derivative gain, N m s/rad"),
    }

    def _allocate(self, batch: int) -> None:
        self._M = np.zeros((batch, self.n, self.n))
        self._b = np.zeros((batch, self.n))

    def _compute(self, q, qd, q_d, qd_d, qdd_d):
        p = self.params
        _, b = self.nominal.dynamics(q, qd, self._M, self._b)  # b = C(q, q̇)q̇ + G(q)
        u = p["Kp"] * (q_d - q) + p["Kd"] * (qd_d - qd) + b
        self._signals = {"u0": u}
        return u


def make(env: Any, **kwargs: Any) -> PDPlus:
    """The factory of ``examples.my_controller:make``: ``(env, **parameters) -> policy``."""
    return controllers.make_controller("pd_plus", env, **kwargs)
