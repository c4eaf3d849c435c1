"""The effect host: the part of an env that evaluates faults and disturbances.

:class:`EffectHost` is mixed into :class:`envs.Puma560Env` (and into the tiny
test env of ``tests/wrappers``).  It keeps the active actuator faults, the
friction model and the torque disturbances, and evaluates them at every
physics step.  The wrappers of :mod:`envs.wrappers` install effects on the
host with :meth:`add_effect` / :meth:`remove_effect`; that is how a wrapper's
effect acts at physics rate, inside the env's control period.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from .effects import (
    FAULT_TYPES,
    SENSOR_FAULT_TYPES,
    ActuatorFault,
    Disturbance,
    Payload,
    SensorFault,
    make_disturbance,
    make_fault,
    make_friction,
)

__all__ = ["EffectHost"]


class EffectHost:
    """Mixin holding the plant effects of an env with ``n`` actuated joints.

    Subclasses call :meth:`_init_effects` in ``__init__`` and
    :meth:`_reset_effects` in ``reset``, and use :meth:`_apply_faults` and
    :meth:`_effect_torques` at each physics step.
    """

    _faults: list[ActuatorFault]
    _disturbances: list[Disturbance]
    _friction: Disturbance | None
    _payloads: list[Payload]
    _sensor_faults: list[SensorFault]

    def _init_effects(self, n: int, *, friction: Any = None, disturbances: Iterable[Any] = (),
                      faults: Iterable[Any] = ()) -> None:
        self._n_effect_joints = n
        self._faults = []
        self._disturbances = []
        self._payloads = []
        self._sensor_faults = []  # act on the measurement only (envs.measurement)
        self._friction = None
        self.set_friction(friction)
        for spec in disturbances:
            self.add_effect(make_disturbance(spec))
        for spec in faults:
            self.add_effect(make_fault(spec))

    # -- public API used by the wrappers -----------------------------------------

    @property
    def faults(self) -> tuple[ActuatorFault, ...]:
        """The actuator faults, in the order they are applied."""
        return tuple(self._faults)

    @property
    def sensor_faults(self) -> tuple[SensorFault, ...]:
        """The sensor faults, in the order they corrupt the measurement."""
        return tuple(self._sensor_faults)

    @property
    def disturbances(self) -> tuple[Disturbance, ...]:
        """The torque disturbances and payloads (friction excluded)."""
        return tuple(self._disturbances) + tuple(self._payloads)

    @property
    def friction(self) -> Disturbance | None:
        return self._friction

    def set_friction(self, friction: Any) -> None:
        """``None`` / ``"paper"`` (68) / ``"toolbox"`` / a spec dict / a Disturbance."""
        model = make_friction(friction)
        if model is not None:
            model.bind(self._n_effect_joints)
        self._friction = model
        self._on_effects_changed()

    def add_effect(self, effect: Any) -> Any:
        """Install a fault or disturbance (object or spec dict); returns the effect object.

        A spec dict is a fault if its type is a fault type (actuator or sensor), else a
        disturbance.
        """
        if isinstance(effect, dict):
            is_fault = effect.get("type") in FAULT_TYPES or effect.get("type") in SENSOR_FAULT_TYPES
            effect = make_fault(effect) if is_fault else make_disturbance(effect)
        if not isinstance(effect, (ActuatorFault, Disturbance, SensorFault)):
            raise ValueError(f"an effect must be an ActuatorFault, a Disturbance or a spec dict, got {effect!r}")
        effect.bind(self._n_effect_joints)
        if isinstance(effect, Payload):
            self._payloads.append(effect)
            self._on_payloads_changed()
        elif isinstance(effect, Disturbance):
            self._disturbances.append(effect)
        elif isinstance(effect, ActuatorFault):
            self._faults.append(effect)
        elif isinstance(effect, SensorFault):
            self._sensor_faults.append(effect)
        else:
            raise ValueError(f"an effect must be an ActuatorFault, a Disturbance or a spec dict, got {effect!r}")
        self._on_effects_changed()
        return effect

    def remove_effect(self, effect: Any) -> None:
        """Uninstall an effect added by :meth:`add_effect` (identity match)."""
        for group in (self._faults, self._disturbances, self._payloads, self._sensor_faults):
            for i, e in enumerate(group):
                if e is effect:
                    del group[i]
                    if group is self._payloads:
                        self._on_payloads_changed()
                    self._on_effects_changed()
                    return
        raise ValueError(f"{effect!r} is not installed on this env")

    def effect_specs(self) -> dict[str, Any]:
        """JSON-serialisable specs of the installed effects."""
        return {
            "friction": None if self._friction is None else self._friction.to_spec(),
            "disturbances": [d.to_spec() for d in self.disturbances],
            "faults": [f.to_spec() for f in (*self._faults, *self._sensor_faults)],
        }

    # -- used by the subclass -----------------------------------------------------

    def _on_effects_changed(self) -> None:
        """Hook: an effect was added or removed, or the friction replaced."""

    def _on_payloads_changed(self) -> None:
        """Hook: the subclass re-applies its plant model when payloads change."""

    def _fault_profile(self, t: float) -> list[float]:
        """Per joint, the largest actuator-fault profile gamma(t) of (4) (0 where no fault is
        active): ``info["fault_profile"]`` at reset."""
        profile = [0.0] * self._n_effect_joints
        for f in self._faults:
            g = f.profile(t)
            i = f.index
            if g > profile[i]:
                profile[i] = g
        return profile

    def _reset_effects(self, rng: np.random.Generator, dt: float, n_steps: int) -> None:
        for effect in (*self._faults, *self._disturbances, *self._payloads, *self._sensor_faults):
            effect.reset(rng, dt, n_steps)
        if self._friction is not None:
            self._friction.reset(rng, dt, n_steps)
