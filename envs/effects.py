"""The fault and disturbance library: actuator faults, plant torque effects, sensor faults.

Each built-in type is declared once, here: a spec dataclass (its fields are the JSON
spec's fields, and their validation follows from the fields' declarations), its
torque as a compiled function (numba) on one row of parameters, its profile (4), a
label for videos, a magnitude for the sweep report and how the scenario sampler draws
it.  The env evaluates all of them by one compiled function, :func:`effect_step`,
over a table of effects (one row of parameters per effect) for B envs at once.

Adding a built-in type touches this module and its test: its dataclass (with
``code``, ``params``, and ``label`` / ``magnitude`` / ``sample`` if it is a fault),
its compiled torque, and one branch of :func:`_evaluate`.  :data:`FAULT_TYPES`,
:data:`DISTURBANCE_TYPES`, the spec validation, :func:`fault_label`,
:func:`fault_magnitude` and :class:`envs.ScenarioSampler` follow from the declaration.

Two kinds of plant effect
-------------------------
* **Actuator faults** transform the commanded torque into the applied one, in
  the order given (paper (6)): ``tau_c = Gamma tau + Delta_tau``.  Interface:
  ``apply(t, q, qd, tau) -> None`` edits the list ``tau`` in place; ``state(t)`` gives
  ``(active, profile)`` for ``info``.
* **Sensor faults** (:class:`SensorFault`: ``sensor_bias``, ``sensor_drift``,
  ``sensor_freeze``, ``sensor_dropout``) corrupt the *measurement* only, never the
  plant: the env's measurement model (:mod:`envs.measurement`) passes each joint's
  reading through them.  Interface: ``corrupt(t, y) -> None`` edits the list of
  readings ``y`` (one per joint, rad or rad/s) in place; ``profile(t)`` as below.
* **Disturbances** add a generalised torque on the joints.  The paper writes
  friction and load as ``-F(q, qd) - tau_d`` in (1), so :class:`PaperFriction`
  and :class:`PaperLoadDisturbance` add ``-F`` and ``-tau_d``; the generic
  torque disturbances (constant, sine, ...) add their value as written.
  Interface: ``torque(t, q, qd, out) -> None`` adds into the list ``out``.

The methods ``apply`` and ``torque`` of the built-in types run the same compiled
function as the env's table (:func:`_evaluate`), on one row.

User-defined effects: the Python path
-------------------------------------
Subclass :class:`ActuatorFault` (implement ``apply`` and, for ``info``, ``profile``) or
:class:`Disturbance` (implement ``torque``), or give :class:`BiasFault` a callable
``value(t, q, qd, tau) -> float``.  An env with any such effect (or a subclass of a
built-in type: its own ``apply`` may differ) evaluates its effects by a plain Python
loop over the effect objects, in the same order (``Puma560Env._python_effects``), the
built-in ones through their compiled functions; the results are the same bits as the
kernel's for the built-in effects.  The parameters of a built-in effect are read when
it is installed (``env.add_effect``) or the env is reset: to change one during an
episode, remove the effect and add a new one.

Reading of the paper's fault model (71) against (1)
---------------------------------------------------
(1) adds the fault to the *acceleration*, ``gamma(t - T_f) phi``, while (6)-(7)
define it at the actuator: ``tau_c = Gamma tau + Delta_tau`` so that
``phi = M^-1 (Gamma - I) tau + M^-1 Delta_tau``.  (71) lists
``-0.85 tau_2`` and ``-0.3 tau_3``, which are gain faults (Gamma_2 = 0.15,
Gamma_3 = 0.7) in the actuator form, so we read all of (71) at the actuator:
``phi_1`` is a bias torque Delta_tau_1 in N*m on joint 1.  Taking phi_1 as an
acceleration instead would multiply it by M_11 (about 3-4 kg m^2 here).

Time profile (4)
----------------
``gamma(t) = 0`` for ``t < onset`` and ``1 - exp(-rate (t - onset))`` after;
``rate=None`` (or inf) is an abrupt fault (gamma = 1 at onset).  The paper's (4) asks
for ``iota_i > 0``: ``rate`` must be positive, and ``rate=0`` is refused (in (4) it
would be ``gamma = 1 - e^0 = 0`` for ever, a fault that never develops; it is not a
way of writing "abrupt").  A gain fault
then applies ``1 + gamma (Gamma - 1)``, a bias fault ``gamma Delta_tau``.
``end`` (optional) is the recovery time: the fault is gone for ``t >= end``.

Specs
-----
Every effect has a JSON-serialisable spec (``to_spec()``), and
:func:`make_fault` / :func:`make_disturbance` build effects from specs, e.g.
``{"type": "gain", "joint": 2, "value": 0.15, "onset": 30.0, "rate": null}``.
``joint`` is the joint's number, 1-6, as in the paper.  Invalid specs raise
``ValueError`` naming the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import numba
import numpy as np

from .model import PUMA_TORQUE_LIMITS

__all__ = [
    "ActuatorFault",
    "GainFault",
    "BiasFault",
    "PaperPhi1Fault",
    "StuckFault",
    "IntermittentFault",
    "PartialSaturationFault",
    "DeadZoneFault",
    "Disturbance",
    "PaperFriction",
    "ToolboxFriction",
    "PaperLoadDisturbance",
    "ConstantTorque",
    "SineTorque",
    "StepTorque",
    "ImpulseTorque",
    "RandomTorque",
    "Payload",
    "SensorFault",
    "SensorBias",
    "SensorDrift",
    "SensorFreeze",
    "SensorDropout",
    "FAULT_TYPES",
    "SENSOR_FAULT_TYPES",
    "DISTURBANCE_TYPES",
    "FRICTION_TYPES",
    "EffectTable",
    "effect_step",
    "make_fault",
    "make_disturbance",
    "make_friction",
    "paper_faults",
    "paper_disturbances",
    "time_profile",
    "fault_label",
    "fault_magnitude",
    "forcing_hz",
]

# inline="always": numba inlines each type's function into _evaluate and effect_step (its IR,
# before LLVM), which spares a call with six array arguments per effect and env; the same
# IEEE operations in the same order, so the same bits (tests/envs/golden.py).
_jit = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
_INF = math.inf


# --------------------------------------------------------------------------- validation


def _number(value: Any, field: str, *, lo: float | None = None, hi: float | None = None,
            allow_none: bool = False, allow_inf: bool = False, what: str = "") -> float | None:
    label = f"{what}{field}"
    if value is None:
        if allow_none:
            return None
        raise ValueError(f"{label} must be a number, got None")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label} must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{label} must be finite, got {value!r}")
    if lo is not None and value < lo:
        raise ValueError(f"{label} must be >= {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ValueError(f"{label} must be <= {hi}, got {value!r}")
    return value


def _joint(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= 6:
        raise ValueError(f"{what}joint must be an integer joint number 1-6, got {value!r}")
    return int(value)


def _check_keys(spec: Mapping[str, Any], allowed: Sequence[str], kind: str) -> None:
    extra = sorted(set(spec) - set(allowed) - {"type"})
    if extra:
        raise ValueError(
            f"{kind} spec of type {spec.get('type')!r} has unknown field(s) {extra}; "
            f"allowed fields: {sorted(allowed)}"
        )


# Field declarations: ``_f(rule, default)``; the rule validates and converts the value
# (in the order the fields are declared) and names the field and what is allowed.

def _f(rule: Callable[[Any, str, Any, str], Any] | None, default: Any = dataclasses.MISSING, *,
       spec: bool = True):
    """A spec field with its validation ``rule(obj, name, value, what)`` (``spec=False``:
    accepted in a spec but not written by ``to_spec``)."""
    return dataclasses.field(default=default, metadata={"rule": rule, "spec": spec})


def _num(lo: float | None = None, hi: float | None = None, none: bool = False):
    return lambda obj, name, v, what: _number(v, name, lo=lo, hi=hi, allow_none=none, what=what)


def _r_joint(obj, name, v, what):
    return _joint(v, what)


def _r_onset(obj, name, v, what):
    return _number(v, "onset", lo=0.0, what=what)


def _r_rate(obj, name, v, what):
    rate = _number(v, "rate", lo=0.0, allow_none=True, allow_inf=True, what=what)
    if rate == 0.0:  # (4): iota > 0; with 0, gamma = 1 - e^0 = 0 for ever
        raise ValueError(f"{what}rate must be > 0 (iota of (4), 1/s), or null or inf for an abrupt fault; "
                         "got 0, which in (4) is a fault that never develops")
    return None if rate is not None and math.isinf(rate) else rate  # abrupt: a null or infinite rate


def _abrupt(reason: str):
    def rule(obj, name, v, what):
        if v is not None:
            raise ValueError(f"{what}rate must be null ({reason}), got {v!r}")
        return None
    return rule


def _r_end(obj, name, v, what):
    end = _number(v, "end", lo=0.0, allow_none=True, what=what)
    if end is not None and end <= obj.onset:
        raise ValueError(f"{what}end must be after onset ({obj.onset}), got {v!r}")
    return end


def _r_channel(obj, name, v, what):
    if v not in ("q", "qd"):
        raise ValueError(f"{what}channel must be 'q' (position) or 'qd' (velocity reading), got {v!r}")
    return v


class _Spec:
    """Base of the spec dataclasses: validation from the fields, ``to_spec`` from them."""

    type: ClassVar[str] = ""
    what: ClassVar[str] = ""  # the prefix of error messages, e.g. "gain fault: "

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            rule = f.metadata.get("rule")
            if rule is not None:
                setattr(self, f.name, rule(self, f.name, getattr(self, f.name), self.what))
        self._derive()

    def _derive(self) -> None:
        """Values derived from the fields (after validation)."""

    @classmethod
    def spec_fields(cls) -> tuple[str, ...]:
        """The fields a JSON spec of this type may have."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_spec(self) -> dict[str, Any]:
        spec: dict[str, Any] = {"type": self.type}
        for f in dataclasses.fields(self):
            if f.metadata.get("spec", True):
                v = getattr(self, f.name)
                spec[f.name] = list(v) if isinstance(v, list) else v
        return spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.to_spec()})"

    # -- what the rest of the code asks of a fault type (spec dicts, as stored in results)

    @classmethod
    def label(cls, spec: Mapping[str, Any]) -> str:
        """What the fault does, for the video overlay (``benchmarks.video``)."""
        return str(cls.type)

    @classmethod
    def magnitude(cls, spec: Mapping[str, Any], active: float) -> tuple[str, float]:
        """(panel label, magnitude) for the sweep report's RMSE-against-magnitude figure;
        ``active``: the time the fault is active in the episode, s."""
        return f"{cls.type}", math.nan

    @classmethod
    def forcing_hz(cls, spec: Mapping[str, Any], harmonics: int) -> list[float]:
        """The periodic lines (Hz) the effect forces, for the sweep's limit-cycle test
        (:func:`benchmarks.sweep.scenario_forcing_hz`); none by default."""
        return []

    @classmethod
    def sample(cls, draw: Any) -> dict[str, Any]:
        """A random spec of this type (:class:`envs.scenarios.ScenarioSampler`): ``draw``
        gives ``joint``, ``onset``, ``rate``, ``end`` (drawn for every type, in that
        order), ``u(key)`` (uniform on a distribution range) and ``rng``."""
        raise NotImplementedError(f"the sampler cannot draw {cls.type!r} faults")

    # -- the compiled evaluation of a built-in type -------------------------------

    #: The type's branch of :func:`_evaluate` (None: evaluated by its Python methods).
    code: ClassVar[int | None] = None
    index: int = -1

    def kernel_code(self) -> int | None:
        """The kernel branch of this effect, or None where only its Python methods can
        evaluate it (a user subclass, a bias with a callable value)."""
        return self.code if type(self) in _BUILTIN else None

    def params(self) -> list[float]:
        """The effect's row of parameters for :func:`_evaluate` (``[0]``: joint index)."""
        raise NotImplementedError

    def reset(self, rng: np.random.Generator | None = None, dt: float = 0.0, n_steps: int = 0) -> None:
        """Clear per-episode state (called by the env's ``reset``)."""
        self._state[:] = 0.0

    @property
    def _state(self) -> np.ndarray:
        """Per-episode state of the compiled evaluation (a row of the env's table once installed)."""
        s = self.__dict__.get("_state_row")
        if s is None:
            s = self.__dict__["_state_row"] = np.zeros(STATE_SIZE)
        return s

    @_state.setter
    def _state(self, row: np.ndarray) -> None:
        self.__dict__["_state_row"] = row

    def _aux(self) -> np.ndarray:
        return _NO_AUX

    def _run(self, t: float, q, qd, tau, out) -> float:
        """Evaluate the effect's compiled function on lists (the Python methods)."""
        n = len(tau) if tau is not None else len(out)
        qa = np.zeros(n) if q is None else np.array(q, dtype=np.float64)
        qda = np.zeros(n) if qd is None else np.array(qd, dtype=np.float64)
        ta = np.zeros(n) if tau is None else np.array(tau, dtype=np.float64)
        xa = np.zeros(n) if out is None else np.array(out, dtype=np.float64)
        g = _evaluate(self.code, np.array(self.params(), dtype=np.float64), self._state, self._aux(),
                      t, qa, qda, ta, xa)
        if tau is not None:
            tau[:] = ta.tolist()
        if out is not None:
            out[:] = xa.tolist()
        return g


_NO_AUX = np.zeros(1)
#: Width of the per-effect state row of the table.
STATE_SIZE = 2


@_jit
def _profile4(onset, rate, end, t):
    """gamma(t - T_f) of (4) with the recovery time ``end`` (inf: none); ``rate`` inf: abrupt."""
    if t < onset or t >= end:
        return 0.0
    if rate == _INF:
        return 1.0
    return 1.0 - math.exp(-rate * (t - onset))


@_jit
def _window(onset, end, period, duty, t):
    """1 in the windows ``[onset + k period, onset + k period + duty period)`` before ``end``."""
    if t < onset or t >= end:
        return 0.0
    phase = np.fmod(t - onset, period)  # exact, as math.fmod (which numba lacks)
    return 1.0 if phase < duty * period else 0.0


def _enc(x: float | None) -> float:
    """None (an abrupt rate, no end) as inf, for the compiled functions."""
    return _INF if x is None else x


class _Timed:
    """Onset / rate / end shared by faults and timed disturbances: profile (4)."""

    onset: float
    rate: float | None = None
    end: float | None = None

    def profile(self, t: float) -> float:
        """gamma(t - T_f) of (4), with the recovery time ``end``."""
        return _profile4(self.onset, _enc(self.rate), _enc(self.end), t)

    def _time_params(self) -> list[float]:
        return [self.onset, _enc(self.rate), _enc(self.end)]


def time_profile(t: float, onset: float, rate: float | None = None, end: float | None = None) -> float:
    """The fault time profile gamma(t - T_f) of (4); ``rate=None`` is abrupt."""
    what = ""
    onset = _r_onset(None, "onset", onset, what)
    rate = _r_rate(None, "rate", rate, what)
    end = _number(end, "end", lo=0.0, allow_none=True)
    if end is not None and end <= onset:
        raise ValueError(f"end must be after onset ({onset}), got {end!r}")
    return _profile4(onset, _enc(rate), _enc(end), t)


# --------------------------------------------------------------------------- actuator faults


class ActuatorFault(_Timed, _Spec):
    """Base class of actuator faults on one joint (1-based ``joint``).

    Subclasses implement :meth:`apply` (and :meth:`profile` if not (4)).  The env binds
    the fault to its joint index with :meth:`bind` (raises if the joint is not active).
    """

    joint: int

    #: Keys of the scenario distribution the type's sampler reads, with their defaults
    #: and bounds (merged into :data:`envs.scenarios.DEFAULT_DISTRIBUTION`).
    distribution: ClassVar[dict[str, tuple[list[float], tuple[float | None, float | None]]]] = {}
    #: Whether the sampler draws the joint (False: always joint 1).
    sample_joint: ClassVar[bool] = True

    def bind(self, active_joints: int) -> None:
        if self.joint > active_joints:
            raise ValueError(
                f"fault {self.type!r} on joint {self.joint}, but the env has only "
                f"{active_joints} active joints (joint must be 1-{active_joints})"
            )
        self.index = self.joint - 1

    def apply(self, t: float, q: list[float], qd: list[float], tau: list[float]) -> None:
        if self.code is None:
            raise NotImplementedError
        self._run(t, q, qd, tau, None)

    def state(self, t: float) -> tuple[bool, float]:
        """(active, profile value) at time t, for ``info``."""
        g = self.profile(t)
        return g > 0.0, g



@_jit
def _gain(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[2], p[3], p[4], t)
    if g != 0.0:
        j = int(p[0])
        tau[j] *= 1.0 + g * (p[1] - 1.0)
    return g


@dataclasses.dataclass(eq=False, repr=False)
class GainFault(ActuatorFault):
    """Loss of effectiveness, (6): ``tau_c = (1 + gamma(t) (Gamma - 1)) tau``.

    ``value`` is the remaining effectiveness Gamma in [0, 1]: 0.15 means an 85 %
    loss, as for joint 2 in (71).
    """

    type = "gain"
    what = "gain fault: "
    code = 1
    joint: int = _f(_r_joint)
    value: float = _f(_num(0.0, 1.0))
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)

    def params(self):
        return [self.index, self.value, *self._time_params()]

    @classmethod
    def label(cls, spec):
        return f"gain x{spec['value']:g} ({(1 - spec['value']) * 100:.0f}% loss)"

    @classmethod
    def magnitude(cls, spec, active):
        return "gain: loss of effectiveness 1 - Gamma", 1.0 - float(spec["value"])

    @classmethod
    def sample(cls, d):
        return {"type": "gain", "joint": d.joint, "value": round(d.u("gain_range"), 3), "onset": d.onset,
                "rate": d.rate, "end": d.end}


@_jit
def _bias(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[2], p[3], p[4], t)
    if g != 0.0:
        j = int(p[0])
        tau[j] += g * p[1]
    return g


def _r_bias_value(obj, name, v, what):
    return v if callable(v) else _number(v, "value", what=what)


@dataclasses.dataclass(eq=False, repr=False)
class BiasFault(ActuatorFault):
    """Bias fault, (6): ``tau_c = tau + gamma(t) Delta_tau``, Delta_tau in N*m.

    ``value`` is a constant, or a callable ``value(t, q, qd, tau) -> float`` for a
    time-varying or state-dependent bias (not serialisable; evaluated in Python).
    """

    type = "bias"
    what = "bias fault: "
    code = 2
    joint: int = _f(_r_joint)
    value: float | Callable[..., float] = _f(_r_bias_value)
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)

    def kernel_code(self):
        return None if callable(self.value) else super().kernel_code()

    def params(self):
        return [self.index, self.value, *self._time_params()]

    def bias(self, t, q, qd, tau) -> float:
        value = self.value
        return value(t, q, qd, tau) if callable(value) else value

    def apply(self, t, q, qd, tau):
        if not callable(self.value):
            return self._run(t, q, qd, tau, None)
        g = self.profile(t)  # the Python path of a callable bias
        if g:
            tau[self.index] += g * self.bias(t, q, qd, tau)

    def to_spec(self):
        if callable(self.value):
            raise ValueError("a bias fault with a callable value has no JSON spec")
        return super().to_spec()

    @classmethod
    def label(cls, spec):
        value = spec.get("value")
        return f"bias {value:+g} N*m" if isinstance(value, (int, float)) else "bias torque"

    @classmethod
    def magnitude(cls, spec, active):
        return "bias: |b| (N m)", abs(float(spec["value"]))

    @classmethod
    def sample(cls, d):
        return {"type": "bias", "joint": d.joint, "value": round(d.u("bias_range"), 3), "onset": d.onset,
                "rate": d.rate, "end": d.end}


@_jit
def _phi1(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[2], p[3], p[4], t)
    if g != 0.0:
        j = int(p[0])
        q1, q2, qd1, qd2 = q[0], q[1], qd[0], qd[1]
        tau[j] += g * (p[1] * (20.0 * math.sin(q1 * q2) + 14.0 * math.cos(qd1 * q2) + 12.0 * math.cos(qd1 * qd2)))
    return g


@dataclasses.dataclass(eq=False, repr=False)
class PaperPhi1Fault(ActuatorFault):
    """The paper's fault phi_1 of (71), read as a bias torque on joint 1 (N*m):

    ``Delta_tau_1 = 20 sin(q1 q2) + 14 cos(qd1 q2) + 12 cos(qd1 qd2)``, from t = 20 s.
    """

    type = "paper_phi1"
    what = "paper_phi1 fault: "
    code = 3
    sample_joint = False
    joint: int = _f(_r_joint, 1)
    onset: float = _f(_r_onset, 20.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)
    scale: float = _f(_num(), 1.0)

    def bind(self, active_joints):
        if active_joints < 2:
            raise ValueError("paper_phi1 needs joints 1 and 2 active")
        super().bind(active_joints)

    def params(self):
        return [self.index, self.scale, *self._time_params()]

    def to_spec(self):
        return {"type": self.type, "joint": self.joint, "scale": self.scale, "onset": self.onset,
                "rate": self.rate, "end": self.end}

    @classmethod
    def label(cls, spec):
        return "bias phi1 (71)"

    @classmethod
    def magnitude(cls, spec, active):
        return "paper phi_1 (71): time active (s)", max(active, 0.0) * float(spec.get("scale", 1.0))

    @classmethod
    def sample(cls, d):
        return {"type": "paper_phi1", "joint": 1, "onset": d.onset, "rate": d.rate, "end": d.end, "scale": 1.0}


@_jit
def _stuck(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[1], _INF, p[2], t)
    if g != 0.0:
        j = int(p[0])
        if s[0] == 0.0:  # the output at onset, held until the episode's reset
            s[0] = 1.0
            s[1] = tau[j]
        tau[j] = s[1]
    return g


@dataclasses.dataclass(eq=False, repr=False)
class StuckFault(ActuatorFault):
    """Stuck actuator (lock-in-place): from ``onset`` the output is frozen at the
    value it had at onset, until ``end``.  Abrupt by nature: ``rate`` must be null."""

    type = "stuck"
    what = "stuck fault: "
    code = 4
    joint: int = _f(_r_joint)
    onset: float = _f(_r_onset, 0.0)
    end: float | None = _f(_r_end, None)
    rate: None = _f(_abrupt("a stuck actuator is abrupt"), None, spec=False)

    def params(self):
        return [self.index, self.onset, _enc(self.end)]

    @classmethod
    def magnitude(cls, spec, active):
        return "stuck: time stuck (s)", max(active, 0.0)

    @classmethod
    def sample(cls, d):
        return {"type": "stuck", "joint": d.joint, "onset": d.onset, "end": d.end}


@_jit
def _intermittent(p, s, aux, t, q, qd, tau, ext):
    g = _window(p[4], p[5], p[2], p[3], t)
    if g != 0.0:
        j = int(p[0])
        if p[6] != 0.0:
            tau[j] *= p[1]
        else:
            tau[j] += p[1]
    return g


def _r_kind(obj, name, v, what):
    if v not in ("gain", "bias"):
        raise ValueError(f"{what}kind must be 'gain' or 'bias', got {v!r}")
    return v


def _r_intermittent_value(obj, name, v, what):
    gain = obj.kind == "gain"
    return _number(v, "value", lo=0.0 if gain else None, hi=1.0 if gain else None, what=what)


@dataclasses.dataclass(eq=False, repr=False)
class IntermittentFault(ActuatorFault):
    """A gain or bias fault that comes and goes: active in the windows
    ``[onset + k period, onset + k period + duty period)`` for k = 0, 1, ...,
    until ``end``.  ``kind`` is ``"gain"`` (value = remaining effectiveness in [0, 1])
    or ``"bias"`` (value in N*m)."""

    type = "intermittent"
    what = "intermittent fault: "
    code = 5
    joint: int = _f(_r_joint)
    kind: str = _f(_r_kind)
    value: float = _f(_r_intermittent_value)
    period: float = _f(_num(1e-9))
    duty: float = _f(_num(0.0, 1.0), 0.5)
    onset: float = _f(_r_onset, 0.0)
    end: float | None = _f(_r_end, None)

    def profile(self, t):
        return _window(self.onset, _enc(self.end), self.period, self.duty, t)

    def params(self):
        return [self.index, self.value, self.period, self.duty, self.onset, _enc(self.end),
                1.0 if self.kind == "gain" else 0.0]

    @classmethod
    def forcing_hz(cls, spec, harmonics):
        period = float(spec.get("period", 0.0) or 0.0)  # the on/off windows: k / period
        return [k / period for k in range(1, harmonics + 1)] if period > 0 else []

    @classmethod
    def magnitude(cls, spec, active):
        if spec["kind"] == "gain":
            return "intermittent gain: 1 - Gamma", 1.0 - float(spec["value"])
        return "intermittent bias: |b| (N m)", abs(float(spec["value"]))

    @classmethod
    def sample(cls, d):
        sub = "gain" if d.rng.uniform() < 0.5 else "bias"
        value = round(d.u("gain_range") if sub == "gain" else d.u("bias_range"), 3)
        return {"type": "intermittent", "joint": d.joint, "kind": sub, "value": value,
                "period": round(d.u("period_range"), 3), "duty": round(d.u("duty_range"), 3),
                "onset": d.onset, "end": d.end}


@_jit
def _partial_saturation(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[3], p[4], p[5], t)
    if g != 0.0:
        j = int(p[0])
        bound = p[2] * (1.0 + g * (p[1] - 1.0))
        if tau[j] > bound:
            tau[j] = bound
        elif tau[j] < -bound:
            tau[j] = -bound
    return g


def _r_limit(obj, name, v, what):
    return _number(v, "limit", lo=1e-9, allow_none=True, what=what)


@dataclasses.dataclass(eq=False, repr=False)
class PartialSaturationFault(ActuatorFault):
    """Partial loss of the actuator's range: the motor delivers at most ``fraction`` of
    its torque range, ``|tau_c| <= fraction * limit`` (the commanded torque is clipped).
    With the profile (4) the bound shrinks from ``limit`` to ``fraction * limit``:
    ``tau_c = clip(tau, -b(t), b(t))``, ``b(t) = limit (1 + gamma(t) (fraction - 1))``,
    as the gain fault's effectiveness does.  The FTC literature calls this a partial
    (actuator) saturation fault or a loss of actuator range (e.g. Zhang & Jiang,
    "Bibliographical review on reconfigurable fault-tolerant control systems",
    Annual Reviews in Control 32 (2008), Section 2).

    The range ``limit`` (N*m) defaults to the joint's rated torque of the real PUMA 560
    (``PUMA_TORQUE_LIMITS``: 97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N*m), whatever the env's
    ``action_limits``: with ``"puma"`` limits it is the action bound; with the default
    ``"generous"`` bound (10x, which stands for the paper's absence of input limits, not
    for a stronger motor) a faulty motor still delivers a fraction of the real one's
    rating (a fraction of the generous bound would rarely bind).  Give ``limit`` to use
    another range, e.g. the env's action limit.
    """

    type = "partial_saturation"
    what = "partial_saturation fault: "
    code = 6
    joint: int = _f(_r_joint)
    fraction: float = _f(_num(0.0, 1.0))
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)
    limit: float | None = _f(_r_limit, None)

    distribution = {"partial_saturation_fraction_range": ([0.1, 0.9], (0.0, 1.0))}

    @property
    def range(self) -> float:
        """The healthy range, N*m: ``limit``, or the joint's PUMA rated torque."""
        return float(PUMA_TORQUE_LIMITS[self.joint - 1]) if self.limit is None else self.limit

    def params(self):
        return [self.index, self.fraction, self.range, *self._time_params()]

    @classmethod
    def label(cls, spec):
        return f"saturation at {spec['fraction'] * 100:.0f}% of range"

    @classmethod
    def magnitude(cls, spec, active):
        return "partial saturation: lost range 1 - fraction", 1.0 - float(spec["fraction"])

    @classmethod
    def sample(cls, d):
        return {"type": "partial_saturation", "joint": d.joint,
                "fraction": round(d.u("partial_saturation_fraction_range"), 3), "onset": d.onset,
                "rate": d.rate, "end": d.end}


@_jit
def _dead_zone(p, s, aux, t, q, qd, tau, ext):
    g = _profile4(p[2], p[3], p[4], t)
    if g != 0.0:
        j = int(p[0])
        w = g * p[1]
        u = tau[j]
        if u > w:
            tau[j] = u - w
        elif u < -w:
            tau[j] = u + w
        else:
            tau[j] = 0.0
    return g


@dataclasses.dataclass(eq=False, repr=False)
class DeadZoneFault(ActuatorFault):
    """Actuator dead zone of half-width ``width`` (N*m): no output for ``|u| <= w``,
    ``u - sign(u) w`` above, the symmetric dead zone of unit slope of Tao & Kokotovic,
    "Adaptive control of plants with unknown dead-zones", IEEE Trans. Automatic Control
    39(1), 1994, eq. (2) with ``m_r = m_l = 1``, ``b_r = -b_l = w`` (continuous at
    ``|u| = w``).  With the profile (4) the width grows as ``w(t) = gamma(t) width``.
    """

    type = "dead_zone"
    what = "dead_zone fault: "
    code = 7
    joint: int = _f(_r_joint)
    width: float = _f(_num(0.0))
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)

    distribution = {"dead_zone_width_range": ([0.0, 10.0], (0.0, None))}

    def params(self):
        return [self.index, self.width, *self._time_params()]

    @classmethod
    def label(cls, spec):
        return f"dead zone +-{spec['width']:g} N*m"

    @classmethod
    def magnitude(cls, spec, active):
        return "dead zone: width (N m)", float(spec["width"])

    @classmethod
    def sample(cls, d):
        return {"type": "dead_zone", "joint": d.joint, "width": round(d.u("dead_zone_width_range"), 3),
                "onset": d.onset, "rate": d.rate, "end": d.end}


# --------------------------------------------------------------------------- disturbances


class Disturbance(_Spec):
    """Base class of generalised torque effects (friction, load, noise...).

    ``category`` is ``"friction"`` or ``"disturbance"``, the two columns the env
    reports in ``info``.  ``torque(t, q, qd, out)`` adds into ``out``.
    """

    category: ClassVar[str] = "disturbance"

    def bind(self, active_joints: int) -> None:
        self.n = active_joints
        joint = getattr(self, "joint", None)
        if joint is not None and joint > active_joints:
            raise ValueError(
                f"disturbance {self.type!r} on joint {joint}, but the env has only {active_joints} active joints"
            )
        self.index = (joint - 1) if joint is not None else -1

    def torque(self, t: float, q: list[float], qd: list[float], out: list[float]) -> None:
        if self.code is None:
            raise NotImplementedError
        self._run(t, q, qd, None, out)


@_jit
def _paper_friction(p, s, aux, t, q, qd, tau, ext):
    qd1, qd2, qd3 = qd[0], qd[1], qd[2]
    ext[0] -= 0.5 * qd1 + math.sin(3.0 * q[0]) + 0.5 * math.sin(qd1)
    ext[1] -= 1.3 * qd2 - 1.8 * math.sin(2.0 * q[0]) + 1.1 * math.sin(qd2)
    ext[2] -= p[1] * 1.8 * qd3 - 2.0 * math.sin(q[2]) + 0.15 * math.sin(qd3)
    return 0.0


def _r_sign(obj, name, v, what):
    x = _number(v, "joint3_viscous_sign", what=what)
    if x not in (-1.0, 1.0):
        raise ValueError(f"{what}joint3_viscous_sign must be -1 or +1, got {v!r}")
    return x


@dataclasses.dataclass(eq=False, repr=False)
class PaperFriction(Disturbance):
    """Friction (68) of the paper, applied as ``-F(q, qd)`` per (1); joints 1-3 only.

    ``F1 = 0.5 qd1 + sin(3 q1) + 0.5 sin(qd1)``,
    ``F2 = 1.3 qd2 - 1.8 sin(2 q1) + 1.1 sin(qd2)``,
    ``F3 = -1.8 qd3 - 2 sin(q3) + 0.15 sin(qd3)``.
    The sign of the ``-1.8 qd3`` term is kept as printed (it feeds energy into
    joint 3); ``joint3_viscous_sign=+1`` flips it, for the reproduction notes.
    """

    type = "paper_friction"
    what = "paper friction: "
    category = "friction"
    code = 20
    joint3_viscous_sign: float = _f(_r_sign, -1.0)

    def bind(self, active_joints):
        if active_joints < 3:
            raise ValueError("paper friction (68) needs joints 1-3 active")
        super().bind(active_joints)

    def params(self):
        return [-1.0, self.joint3_viscous_sign]


#: Toolbox motor-side friction (viscous B, Coulomb Tc[+], Tc[-]) and gear ratio G per joint,
#: from roboticstoolbox-python's Puma560 (../shared/reference/puma560_toolbox.json).
TOOLBOX_FRICTION = {
    "B": (0.00148, 0.000817, 0.00138, 7.12e-05, 8.26e-05, 3.67e-05),
    "Tc_pos": (0.395, 0.126, 0.132, 0.0112, 0.00926, 0.00396),
    "Tc_neg": (-0.435, -0.071, -0.105, -0.0169, -0.0145, -0.0105),
    "G": (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686),
}


@_jit
def _toolbox_friction(p, s, aux, t, q, qd, tau, ext):
    n = int(p[1])
    for i in range(n):
        v = qd[i]
        coulomb = p[2 + n + i] if v > 0.0 else (p[2 + 2 * n + i] if v < 0.0 else 0.0)
        ext[i] -= p[2 + i] * v + coulomb
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class ToolboxFriction(Disturbance):
    """The toolbox's viscous + Coulomb friction, joint side: ``F = G^2 B qd + |G| Tc(sign qd)``
    (Tc+ for qd > 0, Tc- for qd < 0, 0 at rest), applied as ``-F``."""

    type = "toolbox_friction"
    what = "toolbox friction: "
    category = "friction"
    code = 21
    scale: float = _f(_num(0.0), 1.0)

    def bind(self, active_joints):
        super().bind(active_joints)
        g = TOOLBOX_FRICTION["G"]
        self._viscous = [self.scale * g[i] ** 2 * TOOLBOX_FRICTION["B"][i] for i in range(active_joints)]
        self._pos = [self.scale * abs(g[i]) * TOOLBOX_FRICTION["Tc_pos"][i] for i in range(active_joints)]
        self._neg = [self.scale * abs(g[i]) * TOOLBOX_FRICTION["Tc_neg"][i] for i in range(active_joints)]

    def params(self):
        return [-1.0, float(self.n), *self._viscous, *self._pos, *self._neg]


FRICTION_TYPES: dict[str, type[Disturbance]] = {
    "paper": PaperFriction, "toolbox": ToolboxFriction,
    # the names they have as disturbance specs (their to_spec()), accepted here too
    "paper_friction": PaperFriction, "toolbox_friction": ToolboxFriction,
}


def make_friction(spec: Any) -> Disturbance | None:
    """``None``/``"none"`` (no friction), ``"paper"`` (68), ``"toolbox"``, a spec dict, or a Disturbance."""
    if spec is None or spec == "none":
        return None
    if isinstance(spec, Disturbance):
        return spec
    if isinstance(spec, str):
        spec = {"type": spec}
    if not isinstance(spec, Mapping) or spec.get("type") not in FRICTION_TYPES:
        raise ValueError(f"friction must be one of None, 'paper', 'toolbox' or a spec with one of these types, got {spec!r}")
    cls = FRICTION_TYPES[spec["type"]]
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    _check_keys(spec, cls.spec_fields(), "friction")
    return cls(**kwargs)


@_jit
def _paper_load(p, s, aux, t, q, qd, tau, ext):
    c, sn = math.cos(t), math.sin(t)
    k = p[1]
    ext[0] -= k * (2.0 * c + 2.0 * sn)
    ext[1] -= k * (1.5 * c * c + 2.0 * c)
    ext[2] -= k * (3.0 * sn - 2.0 * sn * c)
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class PaperLoadDisturbance(Disturbance):
    """Load disturbance (69), applied as ``-tau_d(t)`` per (1); joints 1-3:

    ``tau_d = [2 cos t + 2 sin t, 1.5 cos^2 t + 2 cos t, 3 sin t - 2 sin t cos t]`` N*m.
    """

    type = "paper_load"
    what = "paper_load disturbance: "
    code = 22
    scale: float = _f(_num(), 1.0)

    def bind(self, active_joints):
        if active_joints < 3:
            raise ValueError("the paper's load disturbance (69) needs joints 1-3 active")
        super().bind(active_joints)

    def params(self):
        return [-1.0, self.scale]


@_jit
def _constant(p, s, aux, t, q, qd, tau, ext):
    ext[int(p[0])] += p[1]
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class ConstantTorque(Disturbance):
    """A constant torque ``value`` (N*m) on ``joint``."""

    type = "constant"
    what = "constant disturbance: "
    code = 23
    joint: int = _f(_r_joint)
    value: float = _f(_num())

    def params(self):
        return [self.index, self.value]


@_jit
def _sine(p, s, aux, t, q, qd, tau, ext):
    ext[int(p[0])] += p[1] * math.sin(p[2] * t + p[3])
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class SineTorque(Disturbance):
    """``amplitude sin(2 pi frequency t + phase)`` N*m on ``joint`` (frequency in Hz)."""

    type = "sine"
    what = "sine disturbance: "
    code = 24
    joint: int = _f(_r_joint)
    amplitude: float = _f(_num())
    frequency: float = _f(_num(0.0))
    phase: float = _f(_num(), 0.0)

    def _derive(self):
        self._omega = 2.0 * math.pi * self.frequency

    @classmethod
    def forcing_hz(cls, spec, harmonics):
        frequency = float(spec.get("frequency", 0.0) or 0.0)
        return [frequency] if frequency > 0 else []

    def params(self):
        return [self.index, self.amplitude, self._omega, self.phase]


@_jit
def _step(p, s, aux, t, q, qd, tau, ext):
    if _profile4(p[2], _INF, p[3], t) != 0.0:
        ext[int(p[0])] += p[1]
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class StepTorque(_Timed, Disturbance):
    """A torque step ``value`` N*m on ``joint`` from ``onset`` (until ``end``)."""

    type = "step"
    what = "step disturbance: "
    code = 25
    joint: int = _f(_r_joint)
    value: float = _f(_num())
    onset: float = _f(_r_onset, 0.0)
    end: float | None = _f(_r_end, None)

    def params(self):
        return [self.index, self.value, self.onset, _enc(self.end)]


@_jit
def _impulse(p, s, aux, t, q, qd, tau, ext):
    if p[2] <= t < p[2] + p[3]:
        ext[int(p[0])] += p[1]
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class ImpulseTorque(Disturbance):
    """A rectangular torque pulse: ``value`` N*m on ``joint`` during
    ``[onset, onset + duration)`` (an angular impulse of value*duration N*m*s)."""

    type = "impulse"
    what = "impulse disturbance: "
    code = 26
    joint: int = _f(_r_joint)
    value: float = _f(_num())
    onset: float = _f(_r_onset)
    duration: float = _f(_num(1e-9), 0.01)

    def params(self):
        return [self.index, self.value, self.onset, self.duration]


@_jit
def _random(p, s, aux, t, q, qd, tau, ext):
    # p: joint index, offset of the sequence in aux, its length, the physics step
    k = min(int(t / p[3] + 0.5), int(p[2]) - 1)
    ext[int(p[0])] += aux[int(p[1]) + k]
    return 0.0


@dataclasses.dataclass(eq=False, repr=False)
class RandomTorque(Disturbance):
    """Band-limited random torque on ``joint``: white noise through a first-order
    low-pass of cut-off ``bandwidth`` Hz, scaled to standard deviation ``std`` N*m
    (a stationary Ornstein-Uhlenbeck process, exact discretisation at the physics step:
    ``x[0] = std w[0]``, ``x[k] = a x[k-1] + std sqrt(1 - a^2) w[k]``,
    ``a = exp(-2 pi bandwidth dt)``, ``w`` i.i.d. standard normal).  Each innovation is used
    once, so every sample, the first included, has variance ``std^2`` and lag-j correlation
    ``a^j`` (tests/wrappers/test_disturbances.py).  The sequence is drawn at ``reset`` from
    the env's ``np_random``."""

    type = "random"
    what = "random disturbance: "
    code = 27
    joint: int = _f(_r_joint)
    std: float = _f(_num(0.0))
    bandwidth: float = _f(_num(1e-9), 2.0)

    def _derive(self):
        self._seq: list[float] = []
        self._seq_array = np.zeros(1)
        self._dt = 1.0

    def reset(self, rng=None, dt=0.0, n_steps=0):
        if rng is None or dt <= 0.0:
            raise ValueError("random disturbance needs the env's rng and physics dt at reset")
        a = math.exp(-2.0 * math.pi * self.bandwidth * dt)
        # Python floats: the same IEEE operations as numpy's scalars, without an overflow
        # warning for an absurd std (the torque is then inf and the episode diverges cleanly)
        w = rng.standard_normal(n_steps + 2).tolist()
        seq = [0.0] * (n_steps + 2)
        b = self.std * math.sqrt(1.0 - a * a)
        x = self.std * w[0]  # stationary start: x[0] ~ N(0, std^2)
        seq[0] = x
        for k in range(1, n_steps + 2):  # once per episode; innovation w[k] enters x[k] only
            x = a * x + b * w[k]
            seq[k] = x
        self._seq = seq
        self._seq_array = np.array(seq)
        self._dt = dt

    def _aux(self):
        return self._seq_array

    def params(self, offset: int = 0):
        return [self.index, float(offset), float(len(self._seq)), self._dt]


#: Bounds of a payload: mass (kg) and each coordinate of its COM in the flange frame (m;
#: the arm's reach is about 0.9 m).  Beyond them the combined inertia tensor overflows.
PAYLOAD_MAX_KG = 100.0
PAYLOAD_MAX_COM_M = 1.0


def _r_mass(obj, name, v, what):
    mass = _number(v, "mass", lo=0.0, what=what)
    if mass > PAYLOAD_MAX_KG:
        raise ValueError(f"{what}mass must be <= {PAYLOAD_MAX_KG:g} kg (40x the PUMA 560's rated 2.5 kg), "
                         f"got {mass!r}")
    return mass


def _r_com(obj, name, v, what):
    if isinstance(v, (str, bytes)) or not isinstance(v, (Sequence, np.ndarray)) or len(v) != 3:
        raise ValueError(f"{what}com must have 3 coordinates (m), got {v!r}")
    return [_number(c, "com", lo=-PAYLOAD_MAX_COM_M, hi=PAYLOAD_MAX_COM_M, what=what) for c in v]


@dataclasses.dataclass(eq=False, repr=False)
class Payload(Disturbance):
    """A payload change at the end effector: ``mass`` kg added to the flange body
    (link 6) at ``com`` (m, in the flange frame) from ``onset``; model uncertainty,
    since the controllers' nominal model does not know it.  It changes the plant
    model (``body_mass``, ``body_ipos``), so it adds no torque itself (and has no row
    in the effect table)."""

    type = "payload"
    what = "payload: "
    mass: float = _f(_r_mass)
    com: Sequence[float] = _f(_r_com, (0.0, 0.0, 0.1))
    onset: float = _f(_r_onset, 0.0)

    def torque(self, t, q, qd, out):
        pass


# --------------------------------------------------------------------------- the kernel


@_jit
def _evaluate(code, p, s, aux, t, q, qd, tau, ext):
    """One effect (its type's ``code``) at time ``t``: edits ``tau`` (faults) or adds into
    ``ext`` (disturbances); returns the fault's profile (0 for disturbances)."""
    if code == 1:
        return _gain(p, s, aux, t, q, qd, tau, ext)
    if code == 2:
        return _bias(p, s, aux, t, q, qd, tau, ext)
    if code == 3:
        return _phi1(p, s, aux, t, q, qd, tau, ext)
    if code == 4:
        return _stuck(p, s, aux, t, q, qd, tau, ext)
    if code == 5:
        return _intermittent(p, s, aux, t, q, qd, tau, ext)
    if code == 6:
        return _partial_saturation(p, s, aux, t, q, qd, tau, ext)
    if code == 7:
        return _dead_zone(p, s, aux, t, q, qd, tau, ext)
    if code == 20:
        return _paper_friction(p, s, aux, t, q, qd, tau, ext)
    if code == 21:
        return _toolbox_friction(p, s, aux, t, q, qd, tau, ext)
    if code == 22:
        return _paper_load(p, s, aux, t, q, qd, tau, ext)
    if code == 23:
        return _constant(p, s, aux, t, q, qd, tau, ext)
    if code == 24:
        return _sine(p, s, aux, t, q, qd, tau, ext)
    if code == 25:
        return _step(p, s, aux, t, q, qd, tau, ext)
    if code == 26:
        return _impulse(p, s, aux, t, q, qd, tau, ext)
    if code == 27:
        return _random(p, s, aux, t, q, qd, tau, ext)
    return math.nan  # unknown code: marks the profile NaN (the table never holds one)


#: Rows of ``eff`` in :func:`effect_step`.
CMD, TAU, FRICTION, EXT, PROFILE = range(5)


@_jit
def effect_step(action, limits, t, qpos, qvel, codes, params, state, seg, aux, eff, qfrc, clipped):
    """The actuator faults and torque effects of B envs at one physics step.

    ``action``, ``limits``, ``qpos``, ``qvel``, ``qfrc``: (B, n); ``t``: (B,).  The table
    (:class:`EffectTable`): ``codes`` (E,), ``params`` (E, P), ``state`` (E, STATE_SIZE),
    ``aux`` (the random sequences), ``seg`` (B, 4): env b's faults are rows
    ``seg[b, 0]:seg[b, 1]``, its friction ``seg[b, 1]:seg[b, 2]``, its disturbances
    ``seg[b, 2]:seg[b, 3]``, each in the order given.  Writes ``eff`` (B, 5, n): the
    command clipped to ``+-limits`` (CMD), the applied torque after the faults (TAU), the
    friction torque (FRICTION), friction plus disturbances (EXT), the largest fault profile
    per joint (PROFILE); ``qfrc = TAU + EXT`` (the motors have gear 1); ``clipped[b]``: the
    number of clipped joints, or -1 (and nothing else written for env b) if an action is
    not finite.
    """
    B, n = action.shape
    for b in range(B):
        cmd = eff[b, CMD]
        bad = False
        count = 0
        for i in range(n):
            x = action[b, i]
            if not math.isfinite(x):
                bad = True
            h = limits[b, i]
            if x > h:
                x = h
                count += 1
            elif x < -h:
                x = -h
                count += 1
            cmd[i] = x
        if bad:
            clipped[b] = -1
            continue
        clipped[b] = count
        tb = t[b]
        q, qd = qpos[b], qvel[b]
        tau, fr, ext, prof = eff[b, TAU], eff[b, FRICTION], eff[b, EXT], eff[b, PROFILE]
        for i in range(n):
            tau[i] = cmd[i]
            ext[i] = 0.0
            prof[i] = 0.0
        for e in range(seg[b, 0], seg[b, 1]):
            g = _evaluate(codes[e], params[e], state[e], aux, tb, q, qd, tau, ext)
            j = int(params[e, 0])
            if g > prof[j]:
                prof[j] = g
        for e in range(seg[b, 1], seg[b, 2]):
            _evaluate(codes[e], params[e], state[e], aux, tb, q, qd, tau, ext)
        for i in range(n):
            fr[i] = ext[i]
        for e in range(seg[b, 2], seg[b, 3]):
            _evaluate(codes[e], params[e], state[e], aux, tb, q, qd, tau, ext)
        for i in range(n):
            qfrc[b, i] = tau[i] + ext[i]


class EffectTable:
    """The effects of B envs as arrays for :func:`effect_step` (see there).

    ``groups``: per env, ``(faults, frictions, disturbances)``, lists of built-in effects
    (``kernel_code()`` not None).  Each effect's per-episode state becomes a view of its
    row of :attr:`state` (the values it had are kept), so its Python methods and the
    kernel share it.  Build the table again after the effects change or are reset.
    """

    def __init__(self, groups: Sequence[tuple[Sequence[Any], Sequence[Any], Sequence[Any]]]):
        rows: list[list[float]] = []
        codes: list[int] = []
        effects: list[Any] = []
        seg = np.zeros((len(groups), 4), dtype=np.int64)
        aux: list[np.ndarray] = [_NO_AUX]
        offset = len(_NO_AUX)
        for b, parts in enumerate(groups):
            seg[b, 0] = len(rows)
            for k, part in enumerate(parts):
                for e in part:
                    if isinstance(e, RandomTorque):
                        rows.append(e.params(offset))
                        seq = e._aux()
                        aux.append(seq)
                        offset += len(seq)
                    else:
                        rows.append(e.params())
                    codes.append(e.kernel_code())
                    effects.append(e)
                seg[b, k + 1] = len(rows)
        width = max((len(r) for r in rows), default=1)
        self.params = np.zeros((max(len(rows), 1), width))
        for i, r in enumerate(rows):
            self.params[i, : len(r)] = r
        self.codes = np.array(codes or [0], dtype=np.int64)
        self.state = np.zeros((max(len(rows), 1), STATE_SIZE))
        for i, e in enumerate(effects):
            self.state[i] = e._state
            e._state = self.state[i]
        self.seg = seg
        self.aux = np.concatenate(aux)
        self.effects = effects


# --------------------------------------------------------------------------- sensor faults


class SensorFault(_Timed, _Spec):
    """Base class of sensor faults on one joint's reading (1-based ``joint``).

    A sensor fault acts on the measurement only (the plant and ``info``'s true state
    are untouched).  ``channel`` is ``"q"`` (the encoder, default) or ``"qd"`` (the
    velocity reading, when the measurement model has one).  The env's measurement
    model calls :meth:`corrupt` once per control step, at the time ``t`` of the
    sample, after quantisation and noise, in the order the faults were given.
    """

    joint: int
    channel: str = "q"
    distribution: ClassVar[dict] = {}
    sample_joint: ClassVar[bool] = True

    def bind(self, active_joints: int) -> None:
        if self.joint > active_joints:
            raise ValueError(
                f"sensor fault {self.type!r} on joint {self.joint}, but the env has only "
                f"{active_joints} active joints (joint must be 1-{active_joints})"
            )
        self.index = self.joint - 1

    def reset(self, rng: np.random.Generator | None = None, dt: float = 0.0, n_steps: int = 0) -> None:
        """Clear per-episode state (called by the env's ``reset``)."""

    def corrupt(self, t: float, y: list[float]) -> None:
        raise NotImplementedError



#: Largest |value| of a sensor bias (rad or rad/s) and |slope| of a drift (rad/s or rad/s²).
SENSOR_OFFSET_MAX = 100.0


@dataclasses.dataclass(eq=False, repr=False)
class SensorBias(SensorFault):
    """Offset of a reading: ``y_m = y + gamma(t) value`` with the profile (4); ``value``
    in rad (``channel="q"``) or rad/s (``"qd"``); incipient with a finite ``rate``."""

    type = "sensor_bias"
    what = "sensor_bias fault: "
    joint: int = _f(_r_joint)
    # bounded, so that a reading stays finite (a bias beyond a full turn or 100 rad/s
    # is no sensor fault of this arm; two of them could otherwise sum to inf)
    value: float = _f(_num(-SENSOR_OFFSET_MAX, SENSOR_OFFSET_MAX))
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)
    channel: str = _f(_r_channel, "q")

    def corrupt(self, t, y):
        g = self.profile(t)
        if g:
            y[self.index] += g * self.value

    @classmethod
    def magnitude(cls, spec, active):
        return "sensor bias: |offset| (rad)", abs(float(spec["value"]))

    @classmethod
    def sample(cls, d):
        return {"type": "sensor_bias", "joint": d.joint, "value": round(d.u("sensor_bias_range"), 4),
                "onset": d.onset, "rate": d.rate, "end": d.end, "channel": "q"}


@dataclasses.dataclass(eq=False, repr=False)
class SensorDrift(SensorFault):
    """Incipient drift of a reading: an offset growing at ``slope`` (rad/s for ``q``,
    rad/s^2 for ``qd``) with the drift rate switched on by the profile (4):
    ``y_m = y + slope * integral_{onset}^{t} gamma(s) ds``, i.e. ``slope (t - onset)``
    for an abrupt onset and ``slope ((t - onset) - (1 - exp(-rate (t - onset))) / rate)``
    for a finite ``rate``.  At ``end`` the sensor is recalibrated (the offset is gone)."""

    type = "sensor_drift"
    what = "sensor_drift fault: "
    joint: int = _f(_r_joint)
    slope: float = _f(_num(-SENSOR_OFFSET_MAX, SENSOR_OFFSET_MAX))
    onset: float = _f(_r_onset, 0.0)
    rate: float | None = _f(_r_rate, None)
    end: float | None = _f(_r_end, None)
    channel: str = _f(_r_channel, "q")

    def offset(self, t: float) -> float:
        """``slope * integral_{onset}^{t} gamma(s) ds`` (0 outside ``[onset, end)``)."""
        if t < self.onset or (self.end is not None and t >= self.end):
            return 0.0
        tau = t - self.onset
        if self.rate is None:
            return self.slope * tau
        r = self.rate
        return self.slope * (tau - (1.0 - math.exp(-r * tau)) / r)

    def corrupt(self, t, y):
        off = self.offset(t)
        if off:
            y[self.index] += off

    @classmethod
    def magnitude(cls, spec, active):
        return "sensor drift: |slope| (rad/s)", abs(float(spec["slope"]))

    @classmethod
    def sample(cls, d):
        return {"type": "sensor_drift", "joint": d.joint, "slope": round(d.u("sensor_drift_range"), 5),
                "onset": d.onset, "rate": d.rate, "end": d.end, "channel": "q"}


class _HoldReading:
    """The held reading of a frozen or dropped-out sensor."""

    def reset(self, rng=None, dt=0.0, n_steps=0):
        self._prev: float | None = None  # the last reading delivered
        self._held: float | None = None  # the value held in the current window

    def _derive(self):
        self.reset()

    def corrupt(self, t, y):
        i = self.index
        if self.profile(t):
            if self._held is None:
                self._held = y[i] if self._prev is None else self._prev
            y[i] = self._held
        else:
            self._held = None
        self._prev = y[i]


@dataclasses.dataclass(eq=False, repr=False)
class SensorFreeze(_HoldReading, SensorFault):
    """Stuck reading: from ``onset`` (until ``end``) the reading stays at the last value
    delivered before the onset (the first reading of the episode if the onset is at its
    start).  Abrupt by nature: ``rate`` must be null."""

    type = "sensor_freeze"
    what = "sensor_freeze fault: "
    joint: int = _f(_r_joint)
    onset: float = _f(_r_onset, 0.0)
    end: float | None = _f(_r_end, None)
    rate: None = _f(_abrupt("a frozen reading is abrupt"), None, spec=False)
    channel: str = _f(_r_channel, "q")

    @classmethod
    def magnitude(cls, spec, active):
        return "sensor freeze: time frozen (s)", max(active, 0.0)

    @classmethod
    def sample(cls, d):
        return {"type": "sensor_freeze", "joint": d.joint, "onset": d.onset, "end": d.end, "channel": "q"}


@dataclasses.dataclass(eq=False, repr=False)
class SensorDropout(_HoldReading, SensorFault):
    """Dropouts: in the windows ``[onset + k period, onset + k period + duty period)``,
    k = 0, 1, ... (until ``end``), no new sample arrives and the last value delivered
    before the window is held (as :class:`IntermittentFault` times its windows)."""

    type = "sensor_dropout"
    what = "sensor_dropout fault: "
    joint: int = _f(_r_joint)
    period: float = _f(_num(1e-9))
    duty: float = _f(_num(0.0, 1.0), 0.5)
    onset: float = _f(_r_onset, 0.0)
    end: float | None = _f(_r_end, None)
    channel: str = _f(_r_channel, "q")

    def profile(self, t):
        return _window(self.onset, _enc(self.end), self.period, self.duty, t)

    @classmethod
    def magnitude(cls, spec, active):
        return "sensor dropout: duty", float(spec["duty"])

    @classmethod
    def sample(cls, d):
        return {"type": "sensor_dropout", "joint": d.joint, "period": round(d.u("period_range"), 3),
                "duty": round(d.u("duty_range"), 3), "onset": d.onset, "end": d.end, "channel": "q"}


# --------------------------------------------------------------------------- registry


FAULT_TYPES: dict[str, type[ActuatorFault]] = {
    cls.type: cls for cls in (GainFault, BiasFault, PaperPhi1Fault, StuckFault, IntermittentFault,
                              PartialSaturationFault, DeadZoneFault)
}
SENSOR_FAULT_TYPES: dict[str, type[SensorFault]] = {
    cls.type: cls for cls in (SensorBias, SensorDrift, SensorFreeze, SensorDropout)
}
DISTURBANCE_TYPES: dict[str, type[Disturbance]] = {
    cls.type: cls
    for cls in (PaperLoadDisturbance, ConstantTorque, SineTorque, StepTorque, ImpulseTorque, RandomTorque, Payload)
}
DISTURBANCE_TYPES["paper_friction"] = PaperFriction
DISTURBANCE_TYPES["toolbox_friction"] = ToolboxFriction

#: The exact types the kernel evaluates (a subclass goes the Python path).
_BUILTIN = frozenset(cls for cls in (*FAULT_TYPES.values(), *DISTURBANCE_TYPES.values()) if cls.code is not None)


def make_fault(spec: Mapping[str, Any] | ActuatorFault | SensorFault) -> ActuatorFault | SensorFault:
    """Build an actuator or sensor fault from a JSON spec (or pass an
    :class:`ActuatorFault` / :class:`SensorFault` through).  Sensor types
    (:data:`SENSOR_FAULT_TYPES`) give a :class:`SensorFault`, which acts on the
    measurement only.

    Example:
        >>> make_fault({"type": "gain", "joint": 2, "value": 0.15, "onset": 30.0}).to_spec()
        {'type': 'gain', 'joint': 2, 'value': 0.15, 'onset': 30.0, 'rate': None, 'end': None}
    """
    if isinstance(spec, (ActuatorFault, SensorFault)):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(
            f"a fault must be a spec dict or an ActuatorFault instance (subclass it, or use "
            f"BiasFault(joint, value=callable) for a custom bias), got {spec!r}"
        )
    kind = spec.get("type")
    types = {**FAULT_TYPES, **SENSOR_FAULT_TYPES}
    if kind not in types:
        raise ValueError(f"fault spec {dict(spec)!r}: unknown type {kind!r}; allowed types: {sorted(types)}")
    fields = types[kind].spec_fields()
    _check_keys(spec, fields, "fault")
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    try:
        return types[kind](**kwargs)
    except TypeError as exc:  # a missing required field
        raise ValueError(f"fault spec {dict(spec)!r}: {exc}; fields of {kind!r}: {list(fields)}") from None


def paper_faults() -> list[dict[str, Any]]:
    """The fault scenario (71) as specs: phi_1 on joint 1 from 20 s, and 85 % and
    30 % loss of effectiveness of actuators 2 and 3 from 30 s, abrupt (Remark 8)."""
    return [
        {"type": "paper_phi1", "joint": 1, "onset": 20.0, "rate": None, "end": None, "scale": 1.0},
        {"type": "gain", "joint": 2, "value": 0.15, "onset": 30.0, "rate": None, "end": None},
        {"type": "gain", "joint": 3, "value": 0.7, "onset": 30.0, "rate": None, "end": None},
    ]


def make_disturbance(spec: Mapping[str, Any] | Disturbance) -> Disturbance:
    """Build a disturbance from a JSON spec (or pass a :class:`Disturbance` through).

    Example:
        >>> make_disturbance({"type": "sine", "joint": 1, "amplitude": 2.0, "frequency": 0.5}).to_spec()["type"]
        'sine'
    """
    if isinstance(spec, Disturbance):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"a disturbance must be a spec dict or a Disturbance instance (subclass it), got {spec!r}")
    kind = spec.get("type")
    if kind not in DISTURBANCE_TYPES:
        raise ValueError(
            f"disturbance spec {dict(spec)!r}: unknown type {kind!r}; allowed types: {sorted(DISTURBANCE_TYPES)}"
        )
    fields = DISTURBANCE_TYPES[kind].spec_fields()
    _check_keys(spec, fields, "disturbance")
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    try:
        return DISTURBANCE_TYPES[kind](**kwargs)
    except TypeError as exc:
        raise ValueError(f"disturbance spec {dict(spec)!r}: {exc}; fields of {kind!r}: {list(fields)}") from None


def paper_disturbances() -> list[dict[str, Any]]:
    """The load disturbance (69) as a spec list (friction (68) is the env's ``friction``)."""
    return [{"type": "paper_load", "scale": 1.0}]


def fault_label(spec: Mapping[str, Any]) -> str:
    """What a fault spec does, in a few words (the video overlay); the type name for an
    unknown type."""
    cls = {**FAULT_TYPES, **SENSOR_FAULT_TYPES}.get(spec.get("type"))
    return str(spec.get("type", "?")) if cls is None else cls.label(spec)


def forcing_hz(scenario: Mapping[str, Any], harmonics: int) -> list[float]:
    """The periodic lines (Hz) a scenario's disturbances and then its faults force (each
    type's ``forcing_hz``: a sine's frequency, an intermittent fault's ``k / period``)."""
    lines: list[float] = []
    for group, types in (("disturbances", DISTURBANCE_TYPES), ("faults", {**FAULT_TYPES, **SENSOR_FAULT_TYPES})):
        for spec in scenario.get(group, []):
            cls = types.get(spec.get("type"))
            if cls is not None:
                lines += cls.forcing_hz(spec, harmonics)
    return lines


def fault_magnitude(spec: Mapping[str, Any], duration: float) -> tuple[str, float]:
    """(panel label, magnitude) of one fault spec for the sweep report's
    RMSE-against-magnitude figure (NaN for an unknown type)."""
    end = duration if spec.get("end") is None else min(float(spec["end"]), duration)
    active = end - float(spec.get("onset", 0.0))
    cls = {**FAULT_TYPES, **SENSOR_FAULT_TYPES}.get(spec["type"])
    return (f"{spec['type']}", math.nan) if cls is None else cls.magnitude(spec, active)
