"""The numeric core of B PUMA 560 envs: one implementation for the single and the vector env.

:class:`StepCore` holds what a control step computes for B envs as arrays, and the
compiled functions that compute it:

* the effects of the table (:func:`envs.effects.effect_step`): the clipped command, the
  applied torque after the actuator faults (6) ``tau_c = Gamma tau + Delta_tau``, friction
  (68) and the disturbances, e.g. the load (69), and ``qfrc_applied = tau_c - F - tau_d``
  of the plant (1);
* the physics sub-steps of a control period (the effects evaluated again at each one,
  the torques reported as their mean over the period);
* :func:`finish_step`: the observation ``[q, qd, q_d, qd_d, qdd_d]`` with the reference
  (70), the info rows, the two reward terms and the bounds test of the divergence check.

The plant is the caller's: :class:`envs.Puma560Env` binds the core (B = 1) to the views of
its ``MjData`` and steps it with ``mujoco.mj_step``; :class:`envs.vector.Puma560VectorEnv`
binds it to the state rows of a ``mujoco.batch.Batch`` of B simulations.  What is per-env
Python (rendering, measurement models, user-defined effects, payload schedules) stays in
:class:`envs.Puma560Env`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numba
import numpy as np

from .effects import CMD, EXT, TAU, EffectTable, effect_step

mj_step = mujoco.mj_step
_NAN = math.nan
from .reference import paper_reference

__all__ = ["StepCore", "finish_step", "divergence_cause", "torque_array", "BAD_STATE_WARNINGS"]

#: MuJoCo warnings on which mj_step resets the data (an unstable simulation)
BAD_STATE_WARNINGS = tuple(
    int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
)
_WARNING_NAMES = dict(zip(BAD_STATE_WARNINGS, ("QPOS", "QVEL", "QACC")))

_EMPTY = EffectTable([([], [], [])])  # no effects: the kernel only clips the action


@numba.njit(cache=True, nogil=True, error_model="numpy")
def finish_step(qpos, qvel, omega, ref, t, eff, scale, lo, hi, vmax, rows, out):
    """Observation, info rows and reward terms of B envs after a step.

    ``qpos``, ``qvel``: (B, n); ``omega``: (B,), the reference (70)'s frequency (NaN: a
    custom reference, already in ``ref``); ``ref``: (B, 3, n) q_d, qd_d, qdd_d at the
    time ``t`` (B,) after the step; ``eff``: (B, 5, n) from :func:`envs.effects.effect_step`.
    Writes ``rows`` (B, 12, n): q, qd, q_d, qd_d, qdd_d, e = q - q_d, the command, the
    applied torque, the fault torque, friction, the disturbances, the fault profile; and
    ``out`` (B, 3): sum(e^2), sum(u^2 scale) (the two terms of the reward) and 1.0 where
    every joint is within ``divergence_velocity`` and ``lo < q < hi`` (0.0: it diverged).
    """
    B, n = qpos.shape
    for b in range(B):
        if omega[b] == omega[b]:
            paper_reference(omega[b], t[b], ref[b])
        r = rows[b]
        err2 = 0.0
        cost = 0.0
        ok = True
        for i in range(n):
            p = qpos[b, i]
            v = qvel[b, i]
            e = p - ref[b, 0, i]
            u = eff[b, 0, i]
            tau = eff[b, 1, i]
            fr = eff[b, 2, i]
            r[0, i] = p
            r[1, i] = v
            r[2, i] = ref[b, 0, i]
            r[3, i] = ref[b, 1, i]
            r[4, i] = ref[b, 2, i]
            r[5, i] = e
            r[6, i] = u
            r[7, i] = tau
            r[8, i] = tau - u
            r[9, i] = fr
            r[10, i] = eff[b, 3, i] - fr
            r[11, i] = eff[b, 4, i]
            err2 += e * e
            cost += u * u * scale[i]
            if not (-vmax < v < vmax and lo[i] < p < hi[i]):  # NaN compares False
                ok = False
        out[b, 0] = err2
        out[b, 1] = cost
        out[b, 2] = 1.0 if ok else 0.0


def _work_size(B: int, n: int) -> int:
    """The length of :class:`StepCore`'s ``work``: the arrays of :func:`_work_views`, then
    ``limits`` (B, n) and ``eff_sub`` (B, 5, n) (see :func:`_effect_work`)."""
    return 5 * B + 3 * n + 1 + 8 * B * n + 6 * B * n


def _work_views(work, B, n):
    """The arrays of :func:`finish_step` in the buffer ``work`` of :class:`StepCore`:
    ``omega`` (B,), ``t_after`` (B,), ``out`` (B, 3), ``scale``, ``lo``, ``hi`` (n,),
    ``vmax`` (1,), ``ref`` (B, 3, n), ``eff`` (B, 5, n) (also in compiled code)."""
    o = 5 * B + 3 * n
    return (work[0:B], work[B : 2 * B], work[2 * B : 5 * B].reshape((B, 3)), work[5 * B : 5 * B + n],
            work[5 * B + n : 5 * B + 2 * n], work[5 * B + 2 * n : o], work[o : o + 1],
            work[o + 1 : o + 1 + 3 * B * n].reshape((B, 3, n)), work[o + 1 + 3 * B * n : o + 1 + 8 * B * n].reshape((B, 5, n)))


_work_views_jit = numba.njit(cache=True, nogil=True)(_work_views)
_work_size_jit = numba.njit(cache=True, nogil=True)(_work_size)


def _pack_table(table: EffectTable, n_envs: int) -> tuple[np.ndarray, np.ndarray]:
    """The constant arrays of an effect table in two buffers (see :func:`_effect_work`):
    ``ints`` = [E, P, len(aux), seg (B, 4), codes (E,)], ``floats`` = [params (E, P), aux]."""
    E, P = table.params.shape
    ints = np.concatenate([[E, P, len(table.aux)], table.seg.reshape(-1), table.codes]).astype(np.int64)
    if table.seg.shape != (n_envs, 4):
        raise ValueError(f"the effect table has {len(table.seg)} envs, the core {n_envs}")
    floats = np.concatenate([table.params.reshape(-1), table.aux])
    return ints, floats


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _effect_work(action, time, sub, t, qpos, qvel, qfrc, clipped, work, ints, floats, state):
    """:func:`envs.effects.effect_step` with its arrays from :class:`StepCore`'s buffers:
    ``work`` (``limits``; ``eff``, or ``eff_sub`` if ``sub``), the table packed by
    :func:`_pack_table` and its ``state``.  ``action``: (B, n), or (n,) for B = 1;
    ``time``: if not NaN, written into ``t[0]`` first (the single env's clock).  Returns
    the least of ``clipped`` (-1: an action was not finite)."""
    B, n = qpos.shape
    if time == time:
        t[0] = time
    o = _work_size_jit(B, n) - 6 * B * n
    limits = work[o : o + B * n].reshape((B, n))
    if sub:
        eff = work[o + B * n : o + 6 * B * n].reshape((B, 5, n))
    else:
        eff = _work_views_jit(work, B, n)[8]
    E, P, m = ints[0], ints[1], ints[2]
    seg = ints[3 : 3 + 4 * B].reshape((B, 4))
    codes = ints[3 + 4 * B : 3 + 4 * B + E]
    params = floats[: E * P].reshape((E, P))
    aux = floats[E * P : E * P + m]
    effect_step(np.ascontiguousarray(action).reshape((B, n)), limits, t, qpos, qvel, codes, params, state, seg, aux,
                eff, qfrc, clipped)
    least = clipped[0]
    for b in range(1, B):
        least = min(least, clipped[b])
    return least


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _finish_work(time, qpos, qvel, work, rows, active):
    """:func:`finish_step` with its arrays from :class:`StepCore`'s ``work``, into the flat
    ``rows`` (B * 12 * n,); ``active`` (B * n,) bool: the fault profile (row 11) > 0;
    ``time``: if not NaN, written into ``t_after[0]`` first (the single env's clock).
    Returns env 0's sums ``(sum(e^2), sum(u^2 scale), ok)``."""
    B, n = qpos.shape
    omega, t, out, scale, lo, hi, vmax, ref, eff = _work_views_jit(work, B, n)
    if time == time:
        t[0] = time
    r = rows.reshape((B, 12, n))
    finish_step(qpos, qvel, omega, ref, t, eff, scale, lo, hi, vmax[0], r, out)
    for b in range(B):
        for i in range(n):
            active[b * n + i] = r[b, 11, i] > 0.0
    return out[0, 0], out[0, 1], out[0, 2]


def divergence_cause(warnings: list[tuple[int, int, int]], clock: float, t: float, tolerance: float,
                     qpos: list[float], qvel: list[float], vmax: float, lo: list[float], hi: list[float]) -> str:
    """What the divergence test saw, in words (only called on a diverged step).

    ``warnings``: MuJoCo's bad-state warnings of the env, ``(warning, count, lastinfo)``
    (``lastinfo`` is the DOF index), so the message MuJoCo prints on stderr is also in
    ``info["divergence_cause"]``; ``clock``: the simulation's time, against the expected
    ``t`` (MuJoCo's reset sets it back to 0); then the speed and joint bounds of
    :func:`finish_step`."""
    seen = [f"MuJoCo: Nan, Inf or huge value in {_WARNING_NAMES[w]} at DOF {info}; the simulation is unstable"
            for w, count, info in warnings if count]
    if seen:
        return "; ".join(seen)
    if abs(clock - t) > tolerance:
        return f"MuJoCo reset the simulation (its clock reads {clock:g} s, expected {t:g} s)"
    for i, v in enumerate(qvel):
        if not math.isfinite(v):
            return f"non-finite velocity of joint {i + 1}"
        if not -vmax < v < vmax:
            return f"joint {i + 1} speed {v:.6g} rad/s beyond divergence_velocity={vmax:g} rad/s"
    for i, x in enumerate(qpos):
        if not math.isfinite(x):
            return f"non-finite position of joint {i + 1}"
        if not lo[i] < x < hi[i]:
            return f"joint {i + 1} at {x:.6g} rad, more than pi past its limit"
    return "diverged"


def torque_array(value, shape: tuple[int, ...], name: str, count) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (torques, N m), or ValueError naming ``name``.

    Real numbers only: no strings, booleans, complex numbers or objects (an int beyond the
    float64 range makes an object array).  ``count`` is how the message states the size
    (``3`` for one env's action, ``(B, 3)`` for a vector env's actions)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        arr = None
    if arr is None or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be {count} real numbers (N*m) within the float64 range, got {value!r}")
    if arr.shape != shape:
        raise ValueError(f"Action dimension mismatch. Expected {shape}, found {arr.shape}")
    return arr.astype(np.float64)


class StepCore:
    """The arrays and compiled steps of B envs with ``n`` actuated joints (see the module).

    Buffers (B = ``n_envs``): ``eff`` (B, 5, n), the rows of :func:`envs.effects.effect_step`
    (command, applied torque, friction, friction plus disturbances, fault profile); ``t``
    (B,), the physics time of the effects (the sub-step's start); ``t_after`` (B,), the time
    after the control step; ``clipped`` (B,), the joints clipped (-1: a non-finite action);
    ``ref`` (B, 3, n), the reference; ``omega`` (B,), the frequency of (70) (NaN: a custom
    reference, written into ``ref`` by the caller); ``out`` (B, 3), :func:`finish_step`'s
    sums; ``limits`` (B, n), the action bounds.  ``table`` is the :class:`EffectTable` of the
    B envs (None: the caller evaluates the effects itself, the Python path).  All but ``t``
    and ``clipped`` are views of one buffer, ``work``, and the table's constant arrays are
    packed in two (:func:`_pack_table`): a compiled call then unboxes few arrays (numba's
    cost per array argument, about 0.1 us, was a good part of a single env's step).

    :meth:`bind` gives the plant: (B, n) arrays ``qpos``, ``qvel``, ``qfrc`` (the
    generalised force the kernel writes, ``qfrc_applied``), and how a physics step of every
    env is taken: one ``MjData`` (B = 1) or a callable with the clocks as an array.
    """

    def __init__(self, n_envs: int, active_joints: int, *, action_limits: np.ndarray, n_substeps: int,
                 scale: np.ndarray, lo: np.ndarray, hi: np.ndarray, divergence_velocity: float):
        B, n = int(n_envs), int(active_joints)
        self.n_envs, self.active_joints, self.n_substeps = B, n, int(n_substeps)
        # the arrays of the compiled calls live in one buffer, `work` (_work_views, then the
        # limits and eff_sub): one array argument instead of nine
        work = self.work = np.zeros(_work_size(B, n))
        views = _work_views(work, B, n)
        self.omega, self.t_after, self.out, self.scale, self.lo, self.hi, vmax, self.ref, self.eff = views
        self.omega[:] = math.nan
        self.scale[:] = np.asarray(scale, dtype=np.float64)
        self.lo[:] = np.asarray(lo, dtype=np.float64)
        self.hi[:] = np.asarray(hi, dtype=np.float64)
        self.vmax = vmax[0] = float(divergence_velocity)
        o = _work_size(B, n) - 6 * B * n
        self.limits = work[o : o + B * n].reshape((B, n))
        self.limits[:] = np.broadcast_to(np.asarray(action_limits, dtype=np.float64), (B, n))
        self.eff_sub = work[o + B * n :].reshape((B, 5, n))
        self.t = np.zeros(B)
        self.clipped = np.zeros(B, dtype=np.int64)
        self._table: EffectTable | None = None
        self.qpos = self.qvel = self.qfrc = None
        self.physics: Callable[[], None] | None = None
        self._model = self._data = None

    def bind(self, qpos: np.ndarray, qvel: np.ndarray, qfrc: np.ndarray, physics: Callable[[], None] | None = None,
             *, t: np.ndarray | None = None, model: mujoco.MjModel | None = None,
             data: mujoco.MjData | None = None) -> None:
        """The plant of the B envs: (B, n) views ``qpos``, ``qvel``, ``qfrc`` and either
        ``physics()`` with ``t``, the envs' clocks as a (B,) array (a ``mujoco.batch.Batch``:
        its ``step`` and bound ``time``), or (B = 1) ``model`` and ``data``: then a physics
        step is ``mujoco.mj_step(model, data)`` and ``t[0]`` is loaded from ``data.time``."""
        self.qpos, self.qvel, self.qfrc = qpos, qvel, qfrc
        self.physics = physics
        self._model, self._data = model, data
        if t is not None:
            self.t = t
        self._pack()

    @property
    def table(self) -> EffectTable | None:
        """The effect table of the B envs (None: the caller evaluates the effects)."""
        return self._table

    @table.setter
    def table(self, table: EffectTable | None) -> None:
        self._table = table
        self._pack()

    def _pack(self) -> None:
        # the arguments of _effect_work, packed once (a step then unpacks one tuple per call);
        # finish_args: finish_step's, for the vector env's finish()
        table = self._table if self._table is not None else _EMPTY
        if table is _EMPTY and self.n_envs != 1:
            table = EffectTable([([], [], [])] * self.n_envs)
        ints, floats = _pack_table(table, self.n_envs)
        self._effect_args = (self.t, self.qpos, self.qvel, self.qfrc, self.clipped, self.work, ints, floats,
                             table.state)
        self.finish_args = (self.qpos, self.qvel, self.omega, self.ref, self.t_after, self.eff, self.scale,
                            self.lo, self.hi, self.vmax)

    def effects(self, action: np.ndarray, eff: np.ndarray, table: EffectTable | None = None) -> None:
        """The clipped command and the effects of ``table`` (default: :attr:`table`, or none)
        at the times ``t``, into ``eff`` and ``qfrc``: :func:`envs.effects.effect_step`."""
        if table is None:
            table = self._table if self._table is not None else _EMPTY
        effect_step(action, self.limits, self.t, self.qpos, self.qvel, table.codes, table.params, table.state,
                    table.seg, table.aux, eff, self.qfrc, self.clipped)

    def advance(self, action: np.ndarray, effects: Callable[[np.ndarray, np.ndarray], None] | None = None,
                before: Callable[[], None] | None = None) -> bool:
        """The physics of one control step of the B envs under ``action`` (B, n), N m
        (B = 1: also (n,)).

        At each of the ``n_substeps`` physics steps: the clocks, the caller's ``before()``
        (the single env's payload schedule), the effects at the step's start
        (``effects(command, eff)``, default the table's by :func:`envs.effects.effect_step`),
        then the physics.  The torques of ``eff`` (TAU, FRICTION, EXT) are the mean over the
        sub-steps; the command and the fault profile are the first sub-step's.  Returns
        False, before any physics, if an action is not finite (``clipped`` reads -1 there).
        """
        d = self._data
        time = d.time if d is not None else _NAN
        args = self._effect_args
        if before is None and effects is None:  # the clock is set by the kernel
            least = _effect_work(action, time, False, *args)
        else:
            if d is not None:
                self.t[0] = time
            if before is not None:
                before()
            if effects is None:
                least = _effect_work(action, math.nan, False, *args)
            else:
                effects(action.reshape(self.n_envs, -1), self.eff)
                least = self.clipped.min()
        if least < 0:
            return False
        if d is not None:
            mj_step(self._model, d)
        else:
            self.physics()
        n_sub = self.n_substeps
        if n_sub > 1:  # report the mean over the control period
            eff, sub = self.eff, self.eff_sub
            cmd = eff[:, CMD].copy()
            acc = eff[:, TAU : EXT + 1].copy()
            for _ in range(1, n_sub):
                if d is not None:
                    self.t[0] = d.time
                if before is not None:
                    before()
                if effects is None:
                    _effect_work(cmd, math.nan, True, *args)
                else:
                    effects(cmd, sub)
                if d is not None:
                    mj_step(self._model, d)
                else:
                    self.physics()
                acc = acc + sub[:, TAU : EXT + 1]
            eff[:, TAU : EXT + 1] = acc / n_sub
        return True

    def finish(self, rows: np.ndarray) -> np.ndarray:
        """:func:`finish_step` of the B envs at the times ``t_after`` into ``rows`` (B, 12, n);
        returns ``out`` (B, 3)."""
        finish_step(*self.finish_args, rows, self.out)
        return self.out

    def diverged_rows(self, last_obs: np.ndarray, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rows and sums of a diverged step for the envs ``ids`` (default all): the last
        finite observations ``last_obs`` (len(ids), 5n) and the error they show, with this
        step's torques, non-finite ones (the blow-up's) read as 0."""
        n = self.active_joints
        m = len(last_obs)
        ids = slice(None) if ids is None else ids
        rows, out = np.empty((m, 12, n)), np.zeros((m, 3))
        finish_step(last_obs[:, :n], last_obs[:, n : 2 * n], np.full(m, math.nan),
                    last_obs[:, 2 * n :].reshape(m, 3, n), self.t_after[ids], self.eff[ids], self.scale, self.lo,
                    self.hi, self.vmax, rows, out)
        np.nan_to_num(rows, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return rows, out
