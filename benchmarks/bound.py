"""``puma560 bound``: the best tracking any controller could reach on a scenario (issue 17).

A finite-horizon optimal control problem, solved with CasADi and IPOPT, over the whole
horizon ``[0, T]`` of one env configuration::

    minimise    J(u) = (1/T) integral_0^T sum_j (q_j(t) - q_d,j(t))^2 dt
    subject to  M(q) qdd + C(q, qd) qd + g(q) = tau_c(t, q, qd, u) - F(q, qd) - tau_d(t)   (1), (6)
                |u_i(t)| <= action_limits_i,   q(0), qd(0) = the env's reset state,
                q, qd within the env's divergence limits (joint range +- pi, |qd| < 50 rad/s),

with the reference (70) (:mod:`envs.reference`), the friction (68) and the load (69)
(:mod:`envs.effects`), and every actuator fault of the scenario, (6) with the profile (4),
as a known function of time and state (``tau_c = Gamma(t) u + Delta_tau(t, q, qd)``; the
paper's (71) is phi_1 on joint 1 from 20 s and gain faults on joints 2 and 3 from 30 s).
The solver knows all of it in advance: it is a controller with perfect knowledge of the
plant, the faults and the disturbances, and of the future.  ``M, C, g`` are the MuJoCo
model's own rigid-body dynamics (with the armature), written symbolically by
:func:`rne_function` from the model's bodies (tied to ``mj_fullM``/``qfrc_bias`` and to the
Robotics Toolbox's Puma560 by ``tests/benchmarks/test_bound.py``).

What is bounded
---------------
``J`` is the mean over time of the *sum over the joints* of the squared error; its value
is reported as ``mse_sum`` (rad^2) with ``mse_mean = mse_sum / n``.  For a controller with
per-joint RMSE ``E_j`` (:func:`benchmarks.metrics.rmse`), ``sum_j E_j^2 >= mse_sum`` is
the claim; nothing is claimed about each joint alone (the optimum may trade joint 1's
error for joint 2's), so ``rmse`` of the bound is the optimal trajectory's RMSE per
joint, not a per-joint bound.

How strong the claim is (read this before quoting a number)
-----------------------------------------------------------
* IPOPT finds a *local* minimum of a non-convex problem.  The value is the error of a
  realisable torque signal (the replay test runs it in the MuJoCo env), so it is an
  upper estimate of the true infimum; it is a valid lower bound on a controller only
  where it is below that controller's error, which ``tests/benchmarks/test_bound.py``
  checks for the Table I set, live.  Warm-starting from a CTC run makes the local
  minimum at least as good as CTC up to the discretisation.  A solve stopped by
  ``max_iter`` is reported as such (``solver.status``); its trajectory is still admissible
  to ``solver.max_shooting_defect``, so its value is still an achievable error.
* A windowed or decomposed solve is not used: every solve is over the whole horizon.
* Transcription: direct multiple shooting over the whole horizon (no windows), ``N =
  T / dt`` intervals, the torque piecewise constant on each (``dt`` = 10 ms by default, a
  multiple of the env's 1 ms control period), each interval integrated by ``substeps``
  classical Runge-Kutta 4 steps, the objective integrated in the same RK4 as extra
  states.  The env's controllers may change the torque every 1 ms, so their admissible
  set is larger than the solver's: the bound is the optimum over the 10-ms piecewise-
  constant torques, which is above the 1-ms optimum by a discretisation term.  The
  result records that error: the whole optimal torque sequence re-integrated with 4x
  finer RK4 steps from every node (``discretisation.max_node_defect_rad``, the largest
  gap to the next node, and ``discretisation.objective_rel_change``).
* Grid continuation (``coarse_dt``, 40 ms by default): the same problem is first solved on
  a 4x coarser grid from the warm start, and its solution is the initial guess of the
  final solve, which is still the whole-horizon problem on ``dt``: its torques repeated, and
  the fine nodes inside each coarse interval integrated on ``dt`` from the coarse node (so
  the guess's shooting defects are only the RK4 difference between the two grids).
* Faults with a jump in time (abrupt onsets) are exact when the onset is on the grid
  (20 s and 30 s are): the jumps are decided at each RK4 step's midpoint, so the last
  stage before a node does not see a fault starting at that node; an onset off the grid
  acts from the first step whose midpoint is past it (an O(dt) timing error).
* Consistency with the env (``test_replay_in_the_env_matches_the_solver``): the optimal
  torques replayed in the MuJoCo env (semi-implicit Euler at 1 ms) over 0.1 s segments
  started on the optimal state end within 1e-3 rad and 1e-3 rad/s of the solver's nodes,
  and their summed e^2 is within 5 % of the solver's integral.  The env's controllers'
  RMSE is a mean over 1 ms samples, the bound's an RK4 integral: the same quantity to
  that accuracy.
* Speed: the interval function and its first and second derivatives are compiled with
  the system C compiler (``jit``, when ``gcc``/``cc`` is found; ~6x faster than CasADi's
  virtual machine, ~20 s of compilation), and IPOPT uses MUMPS.
* Where the time goes (measured 2026-12-16 with IPOPT's ``print_timing_statistics``, the
  machine shared, load average 2-7 on 2 cores): on the 10 ms grid (4000 intervals, 36 000
  unknowns) an iteration costs ~3.5 s wall, of which the function evaluations ~2.7 s (the
  Lagrangian's Hessian 1.6 s, the constraint Jacobian 0.6 s) and MUMPS ~0.5 s: the
  derivatives, not the linear solver.  Compiling at ``-O1`` instead of ``-O0`` makes the
  Hessian 2.6x faster but its 1.3 MB of C takes 59 s instead of 16 s to compile (unloaded;
  minutes under load), so ``-O0`` is kept.  The iteration count is the larger problem: the
  40 ms solve needs ~300 iterations from CTC, the 10 ms one more than 200.  The objective
  penalises q only and the torque enters affinely, so the problem is singular in the
  torque's high-frequency content (and chatters where a saturated arc meets a tracking
  one); IPOPT corrects the Hessian's inertia at nearly every iteration and takes long,
  short steps.  Tried and not kept: torques scaled to ``|u / limit| <= 1`` (worse: 207
  iterations of the 40 ms solve left it at 0.148 rad^2, against 307 iterations to converge
  unscaled); ``regularisation`` 1e-4 on the 10 ms solve (still not converged after 49
  iterations, 10 min).  HSL's MA27/MA57 are not shipped with the casadi wheel (IPOPT lists
  them, ``libhsl.so`` is absent), so MUMPS it is.
* ``fine_proximal`` (``--fine-proximal RHO``): the fine solve minimises ``J + RHO mean_k
  sum_j ((u_j[k] - u_c,j[k]) / limit_j)^2`` with ``u_c`` the coarse solve's torques.  The
  coarse torques are feasible for it at zero penalty, so the fine optimum's tracking error
  is at most theirs; the penalty gives every torque direction some curvature.
  The value is still the tracking error of a 10 ms torque signal (the penalty is not
  reported in ``mse_sum``), hence an achievable error; it is above the unpenalised 10 ms
  optimum by an amount the result does not certify (the proximal term keeps the solution
  near the coarse one).  Measured on the 40 s PUMA scenario with ``RHO = 1e-2`` (monotone
  barrier from ``mu_init`` 1e-6): 12 well-behaved iterations (defects <= 5e-5), then the
  same long, inertia-corrected steps (defects up to 8e-3 by iteration 17); not converged
  when stopped after 20 iterations.  With ``RHO = 1`` it converges: IPOPT
  ``Solve_Succeeded`` in 15 iterations (46 s) from the 40 ms solution, tracking error
  0.116312 rad^2 (the 40 ms solve's: 0.116379): a polish of the coarse solution on
  the 10 ms grid, not the unpenalised 10 ms optimum, which is lower (an unconverged run
  reached 0.105).  This is the committed PUMA result
  (``benchmarks/bounds/Puma560Fault-v0_puma.json``, its settings inside): the whole command
  took 5.6 min wall, 2.8 min of CPU, at load average 1.6-3.9 on the shared 2 cores (40 ms
  solve 305 iterations, 232 s; compile, warm start and builds the rest).

Unsupported effects (ValueError naming them): stuck faults (their torque depends on the
command at onset), bias faults with a callable value, the toolbox's Coulomb friction
(a discontinuity in qd), random torques and payload changes.

Output (``--out FILE.json``): ``rmse`` (per joint, rad), ``rmse_mean``, ``mse_sum``,
``mse_mean``, ``objective`` (``integral ||e||^2 dt``, rad^2 s), ``numerically_zero``
(``mse_sum`` below :data:`NUMERICAL_ZERO`: exact tracking is feasible, e.g. under the
``generous`` limits), ``solver`` (status, success, iterations, tolerances, times),
``settings`` (dt, substeps, transcription, warm start), ``discretisation`` and the env's
configuration.  ``--trajectory FILE.npz`` also writes the optimal ``t, q, qd, u``.  The exit
status is 1 when IPOPT did not report success (the JSON is written all the same).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import numpy as np

HELP = ("Optimal-control bound: the smallest tracking error (sum over joints of the mean-square error) "
        "any controller could reach on a scenario, solved with CasADi + IPOPT over the whole horizon.")

__all__ = [
    "NUMERICAL_ZERO",
    "rne_function",
    "plant_torque",
    "solve_bound",
    "replay_segment",
    "render_bound_rows",
    "render_bound_section",
    "load_bounds",
    "limits_mode",
    "bound_ratio",
    "add_arguments",
    "main",
]

#: ``mse_sum`` (rad^2) below which the bound is reported as numerically zero: exact
#: tracking is feasible and ratios to the bound are not shown.  The 10-ms piecewise-
#: constant torque alone leaves an error of order (dt^2 qddd / 12)^2 ~ 1e-10 rad^2 on
#: the reference (70); 1e-8 rad^2 (an RMSE of 1e-4 rad) is well above that.
NUMERICAL_ZERO = 1e-8

#: At most this many IPOPT iterations on the coarse grid (its result is only an initial guess).
COARSE_MAX_ITER = 100


# --------------------------------------------------------------------------- dynamics


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def rne_function(model: Any):
    """CasADi function ``tau(q, qd, qdd) = M(q) qdd + C(q, qd) qd + g(q)`` of a MuJoCo model.

    A recursive Newton-Euler (Luh, Walker & Paul 1980) over the model's body tree, in
    body frames: hinge joints at their body's origin, each body's mass, COM
    (``body_ipos``) and inertia (``body_inertia`` about ``body_iquat``), the joint
    armature (``dof_armature``: the reflected motor inertia G^2 Jm) and the model's gravity.
    Bodies without a joint (joints 4-6 removed by :func:`envs.model.load_model`) ride on
    their parent.  Raises ValueError for what it does not model (damping, springs, other
    joint types, a hinge away from its body's origin).
    """
    import casadi as ca

    m = model
    nv = int(m.nv)
    if np.any(m.jnt_type != 3):  # mjJNT_HINGE
        raise ValueError("bound: the symbolic dynamics handle hinge joints only")
    if np.any(np.abs(m.jnt_pos) > 0) or np.any(m.dof_damping != 0) or np.any(m.jnt_stiffness != 0):
        raise ValueError("bound: hinges must sit at their body's origin, with no damping or stiffness")
    q = ca.SX.sym("q", nv)
    qd = ca.SX.sym("qd", nv)
    qdd = ca.SX.sym("qdd", nv)
    nb = int(m.nbody)
    dof_of = [-1] * nb
    for b in range(1, nb):
        if m.body_jntnum[b] > 1:
            raise ValueError("bound: one joint per body at most")
        if m.body_jntnum[b] == 1:
            dof_of[b] = int(m.jnt_dofadr[m.body_jntadr[b]])
    zero = ca.SX.zeros(3, 1)
    w = [zero] * nb
    wd = [zero] * nb
    vd = [zero] * nb
    vd[0] = ca.SX(ca.DM(-np.asarray(m.opt.gravity, dtype=np.float64)))  # gravity as a base acceleration
    E = [None] * nb
    F = [None] * nb
    N = [None] * nb
    for b in range(1, nb):
        p = int(m.body_parentid[b])
        R0 = ca.DM(_quat_to_mat(m.body_quat[b]))
        pos = ca.DM(np.asarray(m.body_pos[b], dtype=np.float64))
        i = dof_of[b]
        if i >= 0:
            a = np.asarray(m.jnt_axis[m.body_jntadr[b]], dtype=np.float64)
            A = ca.DM(np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]))
            rot = ca.DM.eye(3) + ca.sin(q[i]) * A + (1 - ca.cos(q[i])) * (A @ A)  # Rodrigues
            Eb = R0 @ rot
        else:
            Eb = ca.SX(R0)
        E[b] = Eb
        Et = Eb.T
        wp = Et @ w[p]
        vd[b] = Et @ (vd[p] + ca.cross(wd[p], pos) + ca.cross(w[p], ca.cross(w[p], pos)))
        if i >= 0:
            a = ca.DM(a)
            w[b] = wp + a * qd[i]
            wd[b] = Et @ wd[p] + a * qdd[i] + ca.cross(wp, a * qd[i])
        else:
            w[b] = wp
            wd[b] = Et @ wd[p]
        c = ca.DM(np.asarray(m.body_ipos[b], dtype=np.float64))
        Ri = _quat_to_mat(m.body_iquat[b])
        inertia = ca.DM(Ri @ np.diag(m.body_inertia[b]) @ Ri.T)
        ac = vd[b] + ca.cross(wd[b], c) + ca.cross(w[b], ca.cross(w[b], c))
        F[b] = float(m.body_mass[b]) * ac
        N[b] = inertia @ wd[b] + ca.cross(w[b], inertia @ w[b]) + ca.cross(c, F[b])  # about the body origin
    f = [F[b] if b else zero for b in range(nb)]
    n = [N[b] if b else zero for b in range(nb)]
    tau = [None] * nv
    for b in range(nb - 1, 0, -1):  # children have larger ids than their parents in MuJoCo
        i = dof_of[b]
        if i >= 0:
            a = ca.DM(np.asarray(m.jnt_axis[m.body_jntadr[b]], dtype=np.float64))
            tau[i] = ca.dot(a, n[b]) + float(m.dof_armature[i]) * qdd[i]
        p = int(m.body_parentid[b])
        if p:
            pos = ca.DM(np.asarray(m.body_pos[b], dtype=np.float64))
            fb = E[b] @ f[b]
            f[p] = f[p] + fb
            n[p] = n[p] + E[b] @ n[b] + ca.cross(pos, fb)
    return ca.Function("rne", [q, qd, qdd], [ca.vertcat(*tau)], ["q", "qd", "qdd"], ["tau"])


# --------------------------------------------------------------------------- scenario


def _profile(ca, eff, t, ts):
    """gamma(t - T_f) of (4) with the recovery time ``end``, symbolic; the jumps (onset,
    end) are decided at the time ``ts``, the smooth part evaluated at ``t``."""
    if eff.rate is None:
        g = ca.if_else(ts >= eff.onset, 1.0, 0.0)
    else:
        g = ca.if_else(ts >= eff.onset, 1.0 - ca.exp(-eff.rate * (t - eff.onset)), 0.0)
    if eff.end is not None:
        g = ca.if_else(ts >= eff.end, 0.0, g)
    return g


def plant_torque(env: Any, t, q, qd, u, t_switch=None):
    """The generalised torque the plant receives for the command ``u`` (after clipping),
    symbolic: faults applied in the env's order (6), plus friction (68) and the
    disturbances, as the env's step adds them.  Unsupported effects raise ValueError.

    ``t_switch`` (default ``t``) is the time at which the jumps in time (abrupt onsets,
    ends, intermittent windows, steps, impulses) are decided: the shooting intervals pass
    their midpoint, so that a jump on the grid takes effect exactly at its node and the
    last RK4 stage of the interval before it (evaluated at the node) does not see it."""
    import casadi as ca

    from puma560.envs import effects as fx

    if t_switch is None:
        t_switch = t
    ts = t_switch
    base = env.unwrapped
    n = base.active_joints
    tau = [u[i] for i in range(n)]
    for f in base.faults:
        i = f.index
        if type(f) is fx.GainFault:
            tau[i] = tau[i] * (1.0 + _profile(ca, f, t, ts) * (f.value - 1.0))
        elif type(f) is fx.PaperPhi1Fault:
            bias = f.scale * (20.0 * ca.sin(q[0] * q[1]) + 14.0 * ca.cos(qd[0] * q[1]) + 12.0 * ca.cos(qd[0] * qd[1]))
            tau[i] = tau[i] + _profile(ca, f, t, ts) * bias
        elif type(f) is fx.BiasFault and not callable(f.value):
            tau[i] = tau[i] + _profile(ca, f, t, ts) * f.value
        elif type(f) is fx.IntermittentFault:
            on = ca.if_else(ts >= f.onset, 1.0, 0.0)
            if f.end is not None:
                on = ca.if_else(ts >= f.end, 0.0, on)
            phase = ca.fmod(ts - f.onset, f.period)
            on = on * ca.if_else(phase < f.duty * f.period, 1.0, 0.0)
            tau[i] = tau[i] * (1.0 + on * (f.value - 1.0)) if f.kind == "gain" else tau[i] + on * f.value
        else:
            raise ValueError(f"bound: fault {f!r} is not supported (supported: gain, bias with a constant "
                             "value, paper_phi1, intermittent)")
    ext = [0.0] * n
    effects = ([base.friction] if base.friction is not None else []) + list(base.disturbances)
    for d in effects:
        kind = type(d)
        if kind is fx.PaperFriction:
            ext[0] -= 0.5 * qd[0] + ca.sin(3.0 * q[0]) + 0.5 * ca.sin(qd[0])
            ext[1] -= 1.3 * qd[1] - 1.8 * ca.sin(2.0 * q[0]) + 1.1 * ca.sin(qd[1])
            ext[2] -= d.joint3_viscous_sign * 1.8 * qd[2] - 2.0 * ca.sin(q[2]) + 0.15 * ca.sin(qd[2])
        elif kind is fx.PaperLoadDisturbance:
            c, s = ca.cos(t), ca.sin(t)
            ext[0] -= d.scale * (2.0 * c + 2.0 * s)
            ext[1] -= d.scale * (1.5 * c * c + 2.0 * c)
            ext[2] -= d.scale * (3.0 * s - 2.0 * s * c)
        elif kind is fx.ConstantTorque:
            ext[d.index] += d.value
        elif kind is fx.SineTorque:
            ext[d.index] += d.amplitude * ca.sin(2.0 * math.pi * d.frequency * t + d.phase)
        elif kind is fx.StepTorque:
            ext[d.index] += d.value * _profile(ca, d, t, ts)
        elif kind is fx.ImpulseTorque:
            ext[d.index] += d.value * ca.if_else(ca.logic_and(ts >= d.onset, ts < d.onset + d.duration), 1.0, 0.0)
        else:
            raise ValueError(f"bound: effect {d!r} is not supported (supported: paper friction (68), paper_load (69), "
                             "constant, sine, step, impulse)")
    return ca.vertcat(*[a + b for a, b in zip(tau, ext)])


def _reference_sx(env: Any, t):
    """q_d(t) of the env's reference, symbolic (the paper's (70) only)."""
    import casadi as ca

    from puma560.envs.reference import PaperReference

    ref = env.unwrapped.reference
    if not isinstance(ref, PaperReference):
        raise ValueError("bound: only the paper's reference (70) is supported (reference='paper' or 'literal')")
    w = ref.omega
    c, s = ca.cos(w * t), ca.sin(w * t)
    n = env.unwrapped.active_joints
    return ca.vertcat(c - 1.0, -s, c - 1.0, *([0.0] * (n - 3)))


def _stage_functions(env: Any):
    """``f(x, u, t, ts) -> (xdot, e^2)`` (explicit, a 3x3 solve) and ``R(q, qd, a, u, t, ts)``,
    the residual ``M a + C qd + g - tau_plant`` of (1) (implicit, no solve)."""
    import casadi as ca

    base = env.unwrapped
    n = base.active_joints
    rne = rne_function(base.model)
    q, qd, a, u = (ca.SX.sym(name, n) for name in ("q", "qd", "a", "u"))
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    tau_a = rne(q, qd, a)
    plant = plant_torque(env, t, q, qd, u, ts)
    M = ca.jacobian(tau_a, a)
    h = ca.substitute(tau_a, a, ca.SX.zeros(n, 1))
    e = q - _reference_sx(env, t)
    x = ca.vertcat(q, qd)
    f = ca.Function("f", [x, u, t, ts], [ca.vertcat(qd, ca.solve(M, plant - h)), e * e])
    R = ca.Function("R", [q, qd, a, u, t, ts], [tau_a - plant, e * e])
    return f, R


def _jit_options(directory: str, depth: int = 2) -> dict[str, Any]:
    """CasADi options that compile a function, and its derivatives ``depth`` levels deep
    (the Lagrangian's Hessian is a second derivative), with the system C compiler at -O0
    (quick to compile; ~6x faster than CasADi's virtual machine on these functions)."""
    # the files are left to the caller's temporary directory (removed as a whole): CasADi's
    # own clean-up would run when the functions are garbage-collected, after it is gone
    opts: dict[str, Any] = {"jit": True, "compiler": "shell", "jit_cleanup": False, "jit_temp_suffix": True,
                            "jit_name": "bound", "jit_options": {"flags": ["-O0"], "verbose": False, "cleanup": False,
                                                                  "directory": directory.rstrip("/") + "/"}}
    if depth > 0:
        opts["der_options"] = _jit_options(directory, depth - 1)
    return opts


def _have_compiler() -> bool:
    import shutil

    return shutil.which("gcc") is not None or shutil.which("cc") is not None


def _interval_function(env: Any, substeps: int, *, jit_dir: str | None = None):
    """``F(x, u, t0, dt) -> (x(t0 + dt), integral of e_j^2 over the interval per joint)``:
    ``substeps`` classical RK4 steps, the jumps in time decided at each step's midpoint.
    ``jit_dir``: compile F and its derivatives there (:func:`_jit_options`); ``dt`` is an
    input so that the coarse and the fine grid share one compiled function."""
    import casadi as ca

    n = env.unwrapped.active_joints
    f, _ = _stage_functions(env)
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    t = ca.SX.sym("t")
    dt = ca.SX.sym("dt")
    hs = dt / substeps
    xk = x
    cost = ca.SX.zeros(n, 1)
    for k in range(substeps):
        tk = t + k * hs
        tm = tk + 0.5 * hs  # jumps in time are decided at the step's midpoint
        k1, l1 = f(xk, u, tk, tm)
        k2, l2 = f(xk + 0.5 * hs * k1, u, tm, tm)
        k3, l3 = f(xk + 0.5 * hs * k2, u, tm, tm)
        k4, l4 = f(xk + hs * k3, u, tk + hs, tm)
        xk = xk + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        cost = cost + hs / 6.0 * (l1 + 2 * l2 + 2 * l3 + l4)
    opts = _jit_options(jit_dir) if jit_dir is not None else {}
    return ca.Function("F", [x, u, t, dt], [xk, cost], ["x", "u", "t0", "dt"], ["xf", "cost"], opts)


# --------------------------------------------------------------------------- solve


def _warm_start(env: Any, seed: int, steps_per_interval: int, n_intervals: int, x0: np.ndarray,
                progress: bool = False):
    """Nodes and interval torques from a CTC run (``controllers.make_controller("ctc", env)``
    through :func:`benchmarks.evaluate.evaluate`): the state at each node and the mean
    commanded torque over each interval.  A diverged run is padded with the reference."""
    from puma560 import controllers

    from .evaluate import evaluate

    res = evaluate(controllers.make_controller("ctc", env), env, seed=seed, record=False, progress=progress,
                   duration=n_intervals * steps_per_interval * env.unwrapped.control_dt)
    n = env.unwrapped.active_joints
    total = n_intervals * steps_per_interval
    X = np.empty((2 * n, n_intervals + 1))
    U = np.zeros((n, n_intervals))
    X[:, 0] = x0
    steps = int(res.steps)
    for k in range(1, n_intervals + 1):
        j = k * steps_per_interval - 1
        if j < steps:
            X[:n, k], X[n:, k] = res.q[j], res.qd[j]
        else:
            qd_, vd_, _ = env.unwrapped.reference(k * steps_per_interval * env.unwrapped.control_dt)
            X[:n, k], X[n:, k] = qd_, vd_
    tau = np.zeros((total, n))
    tau[: min(steps, total)] = res.tau[:total]
    U[:] = tau.reshape(n_intervals, steps_per_interval, n).mean(axis=1).T
    return X, U, {"policy": "ctc", "diverged": bool(res.diverged), "steps": steps,
                  "rmse": [float(v) for v in np.sqrt(np.mean((res.q - res.q_d) ** 2, axis=0))]}


def _solve_grid(F: Any, x0: np.ndarray, lim: np.ndarray, T: float, dt: float, X0: np.ndarray, U0: np.ndarray,
                *, x_lo: np.ndarray, x_hi: np.ndarray, tol: float, max_iter: int, verbose: bool,
                regularisation: float = 0.0, mu_strategy: str = "adaptive",
                ipopt_options: dict[str, Any] | None = None, proximal: float = 0.0) -> dict[str, Any]:
    """One IPOPT solve of the multiple-shooting NLP on the grid ``dt`` (N = T / dt intervals):
    unknowns the nodes X (2n, N+1) and the torques U (n, N), X[:, 0] = x0, |U| <= lim,
    ``x_lo <= X <= x_hi`` (the env's divergence limits)."""
    import casadi as ca

    n = len(lim)
    N = U0.shape[1]
    Fm = F.map(N)
    tgrid = ca.DM(np.arange(N) * dt).T
    hgrid = ca.DM.ones(1, N) * dt
    X = ca.MX.sym("X", 2 * n, N + 1)
    U = ca.MX.sym("U", n, N)
    Xf, cost = Fm(X[:, :N], U, tgrid, hgrid)
    J = ca.sum1(ca.sum2(cost)) / T
    if regularisation:  # on the torque's changes, normalised by the limits (see solve_bound)
        dU = (U[:, 1:] - U[:, :-1]) / ca.repmat(ca.DM(lim), 1, N - 1)
        J = J + regularisation * ca.sumsqr(dU) / N
    if proximal:  # the distance of the torques to the initial guess's, normalised by the limits
        U0c = np.clip(U0, -lim[:, None], lim[:, None])
        J = J + proximal * ca.sumsqr((U - ca.DM(U0c)) / ca.repmat(ca.DM(lim), 1, N)) / N
    g = ca.vec(Xf - X[:, 1:])
    w = ca.veccat(X, U)
    nx = 2 * n * (N + 1)
    lbx = np.concatenate([np.tile(x_lo, N + 1), (-np.repeat(lim[:, None], N, 1)).ravel(order="F")])
    ubx = np.concatenate([np.tile(x_hi, N + 1), np.repeat(lim[:, None], N, 1).ravel(order="F")])
    lbx[: 2 * n], ubx[: 2 * n] = x0, x0  # the initial state is the env's
    opts = {"ipopt": {"tol": tol, "max_iter": max_iter, "print_level": 5 if verbose else 0,
                      "mu_strategy": mu_strategy, "linear_solver": "mumps", "sb": "yes", **(ipopt_options or {})},
            "print_time": bool(verbose)}
    t0 = time.perf_counter()
    solver = ca.nlpsol("bound", "ipopt", {"x": w, "f": J, "g": g}, opts)
    t_build = time.perf_counter() - t0
    w0 = np.concatenate([X0.ravel(order="F"), np.clip(U0, -lim[:, None], lim[:, None]).ravel(order="F")])
    t0 = time.perf_counter()
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    t_solve = time.perf_counter() - t0
    stats = solver.stats()
    wopt = np.asarray(sol["x"]).ravel()
    Xo = wopt[:nx].reshape((2 * n, N + 1), order="F")
    Uo = wopt[nx:].reshape((n, N), order="F")
    xf, c = Fm(Xo[:, :N], Uo, tgrid, hgrid)
    return {"X": Xo, "U": Uo, "per_joint": np.asarray(c).sum(axis=1), "xf": np.asarray(xf), "tgrid": tgrid,
            "hgrid": hgrid, "status": str(stats.get("return_status")), "success": bool(stats.get("success")),
            "iterations": int(stats.get("iter_count", -1)), "solve_s": t_solve, "build_s": t_build, "dt": dt,
            "n_intervals": N, "objective": float(np.asarray(c).sum())}


def solve_bound(env_id: str, env_kwargs: dict[str, Any] | None = None, *, duration: float | None = None,
                dt: float = 0.01, substeps: int = 1, tol: float = 1e-8, max_iter: int = 300, seed: int = 0,
                warm_start: str = "ctc", verbose: bool = False, return_trajectory: bool = False,
                jit: bool | None = None, coarse_dt: float | None = 0.04, coarse_max_iter: int = COARSE_MAX_ITER,
                progress: bool = False,
                regularisation: float = 0.0,
                mu_strategy: str = "adaptive",
                ipopt_options: dict[str, Any] | None = None,
                fine_ipopt_options: dict[str, Any] | None = None,
                fine_proximal: float = 0.0) -> dict[str, Any]:
    """Solve the bound's optimal control problem (see the module docstring) for one scenario.

    Parameters
    ----------
    env_id, env_kwargs, duration : the scenario (:func:`benchmarks.evaluate.make_env`).
    dt : float
        Shooting interval, s (a multiple of the env's control period; 5-10 ms advised).
    substeps : int
        RK4 steps per interval.
    tol, max_iter : IPOPT's ``tol`` and ``max_iter``.
    seed : int
        The env's reset seed (the initial state).
    warm_start : {"ctc", "reference"}
        Initial guess: a CTC run's trajectory, or the reference with zero torque.
    return_trajectory : bool
        Add ``trajectory`` (``t, q, qd, u`` arrays) to the result.
    jit : bool or None
        Compile the interval function and its derivatives with the C compiler (None: if
        ``gcc``/``cc`` is on the PATH).  Same numbers either way, to rounding.
    coarse_dt : float or None
        Grid continuation: first solve the same problem on this coarser grid (a multiple
        of ``dt``) from the warm start, then the ``dt`` problem from its solution (nodes
        interpolated, torques held).  Only the initial guess of the final solve changes,
        which is still over the whole horizon; None (or not above ``dt``) solves on ``dt``
        directly.
    coarse_max_iter : int
        IPOPT's ``max_iter`` on the coarse grid.
    regularisation : float
        Weight of ``mean_k sum_j ((u_j[k+1] - u_j[k]) / limit_j)^2`` added to the solver's
        objective (0: none).  The reported errors are always the tracking error alone.
    mu_strategy : {"adaptive", "monotone"}
        IPOPT's barrier update.
    ipopt_options : dict or None
        Further IPOPT options for every solve (e.g. ``acceptable_tol``, ``acceptable_iter``);
        recorded in ``settings.ipopt_options``.
    fine_ipopt_options : dict or None
        IPOPT options of the fine solve only, on top of ``ipopt_options``, when a coarse solve
        precedes it (e.g. ``{"mu_strategy": "monotone", "mu_init": 1e-5}``: IPOPT's default
        ``mu_init`` 0.1 pushes the coarse optimum's active torque bounds back into the interior).

    Returns
    -------
    dict (JSON-able except ``trajectory``), the fields of the module docstring.
    """
    import casadi as ca

    from . import io
    from .evaluate import make_env

    for name, value in (("dt", dt), ("tol", tol)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise ValueError(f"bound: {name} must be a positive finite number, got {value!r}")
    for name, value in (("substeps", substeps), ("max_iter", max_iter), ("coarse_max_iter", coarse_max_iter)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"bound: {name} must be a positive integer, got {value!r}")
    if mu_strategy not in ("adaptive", "monotone"):
        raise ValueError(f"bound: mu_strategy must be 'adaptive' or 'monotone', got {mu_strategy!r}")
    for name, value in (("regularisation", regularisation), ("fine_proximal", fine_proximal)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise ValueError(f"bound: {name} must be a non-negative number, got {value!r}")
    for name, value in (("ipopt_options", ipopt_options), ("fine_ipopt_options", fine_ipopt_options)):
        if value is not None and not (isinstance(value, dict) and all(isinstance(k, str) for k in value)):
            raise ValueError(f"bound: {name} must be None or a dict of IPOPT option names, got {value!r}")
    if warm_start not in ("ctc", "reference"):
        raise ValueError(f"bound: warm_start must be 'ctc' or 'reference', got {warm_start!r}")
    if jit is None:
        jit = _have_compiler()
    env = make_env(env_id, env_kwargs, duration=duration)
    import tempfile

    tmp = tempfile.TemporaryDirectory(prefix="puma560_bound_")
    try:
        base = env.unwrapped
        n = base.active_joints
        cdt = base.control_dt
        ratio = dt / cdt
        r = int(round(ratio))
        if r < 1 or abs(ratio - r) > 1e-9 * ratio:
            raise ValueError(f"bound: dt ({dt}) must be a multiple of the env's control period ({cdt})")
        T = base.max_steps * cdt
        N = base.max_steps // r
        if N * r != base.max_steps:
            raise ValueError(f"bound: dt ({dt}) must divide the duration ({T} s)")
        obs, _ = env.reset(seed=seed)
        x0 = np.concatenate([obs[:n], obs[n : 2 * n]])
        lim = np.asarray(base.action_limits, dtype=np.float64)
        t_setup = time.perf_counter()
        _stage_functions(env)  # raises on unsupported effects before any run
        if warm_start == "ctc":
            X0, U0, ws_info = _warm_start(env, seed, r, N, x0, progress=progress)
        else:
            X0 = np.empty((2 * n, N + 1))
            for k in range(N + 1):
                a, b, _ = base.reference(k * dt)
                X0[:n, k], X0[n:, k] = a, b
            X0[:, 0] = x0
            U0 = np.zeros((n, N))
            ws_info = {"policy": None}
        t_ws = time.perf_counter() - t_setup
        # a trajectory the env would end as diverged is not admissible: the env's limits on
        # q (the joint range +- pi, or the range itself if MuJoCo enforces it) and on |qd|
        from puma560.envs.model import JOINT_LIMITS

        pad = 0.0 if base.joint_limits else math.pi
        vmax = base.divergence_velocity
        x_lo = np.concatenate([JOINT_LIMITS[:n, 0] - pad, np.full(n, -vmax)])
        x_hi = np.concatenate([JOINT_LIMITS[:n, 1] + pad, np.full(n, vmax)])
        grid = {"x_lo": x_lo, "x_hi": x_hi, "max_iter": max_iter, "verbose": verbose,
                "regularisation": regularisation, "mu_strategy": mu_strategy, "ipopt_options": ipopt_options}
        t0 = time.perf_counter()
        F = _interval_function(env, substeps, jit_dir=tmp.name if jit else None)
        t_compile = time.perf_counter() - t0
        stages = []
        if coarse_dt is not None and coarse_dt > dt * (1 + 1e-9):
            c = int(round(coarse_dt / dt))
            if c < 2 or abs(c * dt - coarse_dt) > 1e-9 or N % c:
                raise ValueError(f"bound: coarse_dt ({coarse_dt}) must be a multiple (>= 2) of dt ({dt}) dividing "
                                 f"the duration, or None")
            Nc = N // c
            Xc0 = X0[:, ::c]
            Uc0 = U0.reshape(n, Nc, c).mean(axis=2)
            # only an initial guess: a looser tolerance and at most COARSE_MAX_ITER iterations
            coarse = _solve_grid(F, x0, lim, T, coarse_dt, Xc0, Uc0, tol=max(tol, 1e-6),
                                 **dict(grid, max_iter=coarse_max_iter))
            stages.append(coarse)
            U0 = np.repeat(coarse["U"], c, axis=1)
            # the fine nodes inside each coarse interval: integrated on dt from the coarse node
            # with the coarse torque (not interpolated), so the initial guess has near-zero
            # defects and the coarse optimum's error
            X0 = np.empty((2 * n, N + 1))
            X0[:, ::c] = coarse["X"]
            Fc = F.map(Nc)
            tcoarse = np.arange(Nc) * coarse_dt
            for i in range(1, c):
                X0[:, i:N:c] = np.asarray(Fc(X0[:, i - 1 : N : c], coarse["U"], (tcoarse + (i - 1) * dt)[None, :],
                                             np.full((1, Nc), dt))[0])
        if fine_ipopt_options and stages:  # e.g. start the fine solve's barrier near the coarse optimum
            grid["ipopt_options"] = {**(ipopt_options or {}), **fine_ipopt_options}
        final = _solve_grid(F, x0, lim, T, dt, X0, U0, tol=tol, proximal=fine_proximal if stages else 0.0, **grid)
        stages.append(final)
        Xo, Uo, tgrid = final["X"], final["U"], final["tgrid"]
        per_joint = final["per_joint"]  # integral of e_j^2, rad^2 s, explicit RK4 on the solver's nodes and torques
        defect = float(np.abs(final["xf"] - Xo[:, 1:]).max())
        # discretisation: the same torques, 4x finer RK4, from every node
        Ff = _interval_function(env, 4 * substeps).map(N)
        xff, cf = Ff(Xo[:, :N], Uo, tgrid, final["hgrid"])
        fine = float(np.asarray(cf).sum())
        coarse = float(per_joint.sum())
        mse_j = per_joint / T
        out = {
            "env": env_id,
            "env_kwargs": io.to_jsonable(env_kwargs or {}),
            "duration": T,
            "seed": seed,
            "action_limits": lim.tolist(),
            "state_bounds": {"q": [x_lo[:n].tolist(), x_hi[:n].tolist()], "qd_abs": vmax},
            "rmse": np.sqrt(mse_j).tolist(),
            "rmse_mean": float(np.mean(np.sqrt(mse_j))),
            "mse_sum": float(mse_j.sum()),
            "mse_mean": float(mse_j.mean()),
            "objective": coarse,
            "numerically_zero": bool(mse_j.sum() < NUMERICAL_ZERO),
            "bounded": "sum over joints of the mean-square tracking error (rad^2); not each joint",
            "solver": {
                "name": "ipopt (casadi nlpsol, exact Hessian, mumps)",
                "status": final["status"],
                "success": final["success"],
                "iterations": final["iterations"],
                "tol": tol,
                "max_iter": max_iter,
                "max_shooting_defect": defect,
                "solve_s": final["solve_s"],
                "stages": [{k: st[k] for k in ("dt", "n_intervals", "status", "success", "iterations", "objective",
                                                "solve_s", "build_s")} for st in stages],
                "compile_s": t_compile,
                "warm_start_s": t_ws,
                "total_s": time.perf_counter() - t_setup,
                "casadi": ca.__version__,
            },
            "settings": {
                "transcription": "direct multiple shooting over the whole horizon",
                "control": "piecewise constant per interval",
                "integrator": "rk4",
                "dt": dt,
                "substeps": substeps,
                "n_intervals": N,
                "coarse_dt": coarse_dt,
                "coarse_max_iter": coarse_max_iter,
                "regularisation": regularisation,
                "fine_proximal": fine_proximal if stages else 0.0,
                "mu_strategy": mu_strategy,
                "ipopt_options": dict(ipopt_options or {}),
                "fine_ipopt_options": dict(fine_ipopt_options or {}),
                "warm_start": warm_start,
                "warm_start_run": ws_info,
                "jit": bool(jit),
            },
            "discretisation": {
                "fine_substeps": 4 * substeps,
                "max_node_defect_rad": float(np.abs(np.asarray(xff) - Xo[:, 1:])[:n].max()),
                "max_node_defect_rad_s": float(np.abs(np.asarray(xff) - Xo[:, 1:])[n:].max()),
                "objective_fine": fine,
                "objective_rel_change": abs(fine - coarse) / max(coarse, 1e-300),
            },
            "versions": io.versions(),
        }
        if return_trajectory:
            out["trajectory"] = {"t": np.arange(N + 1) * dt, "q": Xo[:n].T.copy(), "qd": Xo[n:].T.copy(),
                                 "u": Uo.T.copy(), "dt": dt}
        return out
    finally:
        env.close()
        tmp.cleanup()


# --------------------------------------------------------------------------- replay


def replay_segment(env: Any, t0: float, q0: Any, qd0: Any, u: Any, dt: float, *, seed: int = 0) -> dict[str, np.ndarray]:
    """Run the torques ``u`` (shape (K, n), each held for ``dt``) in the MuJoCo env from
    the state ``(q0, qd0)`` at time ``t0`` (a multiple of the control period).

    The env is reset (``seed``), then its clock, step count and MuJoCo state are set to
    ``t0`` and ``(q0, qd0)``; faults are functions of time, so they act as in a run that
    reached this state.  Returns ``q, qd`` after each interval (K, n) and ``sq_error``,
    the rectangle-rule integral of ``e_j^2`` over the segment (rad^2 s, per joint).
    """
    import mujoco

    base = env.unwrapped
    cdt = base.control_dt
    r = int(round(dt / cdt))
    k0 = int(round(t0 / cdt))
    if abs(k0 * cdt - t0) > 1e-9 or abs(r * cdt - dt) > 1e-9:
        raise ValueError("replay_segment: t0 and dt must be multiples of the control period")
    if base.faults and any(type(f).__name__ in ("StuckFault",) for f in base.faults):
        raise ValueError("replay_segment: stuck faults hold a state; not replayable from a mid-run state")
    env.reset(seed=seed)
    d = base.data
    d.qpos[:] = q0
    d.qvel[:] = qd0
    d.time = k0 * cdt
    base._step_count = k0  # the env's clock (t = step_count * control_dt)
    mujoco.mj_forward(base.model, d)
    u = np.asarray(u, dtype=np.float64)
    n = base.active_joints
    q = np.empty((len(u), n))
    qd = np.empty((len(u), n))
    sq = np.zeros(n)
    for k, uk in enumerate(u):
        for _ in range(r):
            obs, _, term, trunc, info = env.step(uk)
            if term:
                raise RuntimeError(f"replay_segment: the env diverged at t = {info['t']}")
            sq += np.asarray(info["tracking_error"]) ** 2 * cdt
        q[k], qd[k] = obs[:n], obs[n : 2 * n]
    return {"q": q, "qd": qd, "sq_error": sq}


# --------------------------------------------------------------------------- report


def bound_ratio(controller_rmse: Any, bound: dict[str, Any]) -> float | None:
    """A controller's ``sum_j E_j^2`` over the bound's ``mse_sum`` (>= 1 if the bound holds);
    None where the bound is numerically zero (exact tracking feasible: no ratio)."""
    if bound.get("numerically_zero") or not bound.get("mse_sum"):
        return None
    e = np.asarray(controller_rmse, dtype=np.float64)
    return float(np.sum(e * e) / bound["mse_sum"])


def render_bound_rows(bound: dict[str, Any], controllers: dict[str, Any] | None = None) -> list[str]:
    """Markdown lines for report.md: the bound's row (RMSE per joint, ``sum E^2``) and, per
    controller (name -> per-joint RMSE), its ``sum_j E_j^2`` as a ratio to the bound's.

    Under the generous limits the bound is numerically zero: the lines say that exact
    tracking is feasible instead of dividing by it."""
    rmse = bound["rmse"]
    n = len(rmse)
    joints = " | ".join(f"E{j + 1} (rad)" for j in range(n))
    head = f"| policy | {joints} | sum E^2 (rad^2) | ratio to bound |"
    sep = "|" + "---|" * (n + 3)
    lines = []
    if bound.get("numerically_zero"):
        lines.append(f"Bound ({bound.get('env')}, limits {bound.get('action_limits')}): sum E^2 = "
                     f"{bound['mse_sum']:.2e} rad^2, about 0 (exact tracking feasible in this mode), so no "
                     "ratio is shown.")
        return lines
    lines += [head, sep]
    cells = " | ".join(f"{v:.4f}" for v in rmse)
    lines.append(f"| **bound** | {cells} | {bound['mse_sum']:.4f} | 1 |")
    for name, e in (controllers or {}).items():
        e = np.asarray(e, dtype=np.float64)
        ratio = bound_ratio(e, bound)
        cells = " | ".join(f"{v:.4f}" for v in e)
        lines.append(f"| {name} | {cells} | {float(np.sum(e * e)):.4f} | {ratio:.2f} |")
    s = bound["solver"]
    lines.append("")
    lines.append(f"Bound: IPOPT {s['status']} in {s['iterations']} iterations (tol {s['tol']:g}), "
                 f"{bound['settings']['transcription']}, dt = {bound['settings']['dt'] * 1e3:g} ms"
                 + (f" (held near the {bound['settings']['coarse_dt'] * 1e3:g} ms solution by a proximal term of weight "
                    f"{bound['settings']['fine_proximal']:g}: an achievable error, possibly above the unpenalised optimum)"
                    if bound["settings"].get("fine_proximal") else "")
                 + "; it bounds the sum over joints of the mean-square error, not each joint.")
    return lines


#: Committed bound results (``puma560 bound --out``), with their solver settings inside.
BOUNDS_DIR = __import__("pathlib").Path(__file__).resolve().with_name("bounds")


def limits_mode(env_kwargs: dict[str, Any] | None) -> str:
    """The actuator mode of an env configuration: "generous" (the default), "puma" or "custom"."""
    value = (env_kwargs or {}).get("action_limits", "generous")
    return value if isinstance(value, str) else "custom"


def load_bounds(directory: Any = None) -> list[dict[str, Any]]:
    """Every bound result (``*.json``) of ``directory`` (default :data:`BOUNDS_DIR`)."""
    from pathlib import Path

    folder = Path(directory) if directory is not None else BOUNDS_DIR
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


def render_bound_section(rows: list[dict[str, Any]], bounds: list[dict[str, Any]] | None = None) -> list[str]:
    """report.md lines: for each bound whose scenario (env id, actuator mode, duration and
    no other env argument) matches rows of ``metrics.json``, the bound row and every
    controller's ``sum_j E_j^2`` as a ratio to it (:func:`render_bound_rows`), one table per
    scenario x mode x parameter set.  Rows without ``actuator_limits`` are "generous"."""
    bounds = load_bounds() if bounds is None else bounds
    L = ["## Optimal-control bound (issue 17)", "",
         "The smallest sum over joints of the mean-square error that any controller could reach, even one "
         "knowing the plant, the faults and the disturbances in advance (`puma560 bound`, CasADi + IPOPT over the "
         "whole horizon; see `benchmarks/bound.py` for what it bounds and how strongly). A controller's ratio is "
         "its sum E1²+E2²+E3² over the bound's: 1 is the best possible.", ""]
    shown = 0
    for b in bounds:
        extra = {k: v for k, v in (b.get("env_kwargs") or {}).items() if k != "action_limits"}
        if extra:
            continue
        mode = limits_mode(b.get("env_kwargs"))
        match = [r for r in rows if r.get("env_id") == b["env"] and r.get("actuator_limits", "generous") == mode
                 and r.get("duration_s") is not None and abs(float(r["duration_s"]) - b["duration"]) < 1e-9
                 and r.get("rmse") and not r.get("diverged")]
        if not match:
            continue
        if b.get("numerically_zero"):  # one line for the scenario and mode: no ratios to show per parameter set
            L.append(f"### `{match[0].get('scenario', b['env'])}` (`{b['env']}`), `{mode}` limits")
            L.append("")
            L += render_bound_rows(b)
            L.append("")
            shown += 1
            continue
        for ps in sorted({r["params"] for r in match}):
            scen = match[0].get("scenario", b["env"])
            L.append(f"### `{scen}` (`{b['env']}`), `{mode}` limits, params = `{ps}`")
            L.append("")
            L += render_bound_rows(b, {r["policy"]: r["rmse"] for r in match if r["params"] == ps})
            L.append("")
            shown += 1
    if not shown:
        L += [f"No run of this report matches a committed bound ({len(bounds)} in `benchmarks/bounds/`: same env, "
              "actuator mode and duration needed).", ""]
    return L


# --------------------------------------------------------------------------- CLI


#: The command line's defaults for the fine solve: the settings that make the 10-ms solve of
#: ``Puma560Fault-v0`` under the PUMA limits converge (``benchmarks/bounds/*_puma.json``
#: records them).  The coarse solve gets more iterations; the fine one starts its monotone
#: barrier at mu = 1e-6 near the coarse solution and holds its torques near the coarse
#: solve's (``fine_proximal``), so its tracking error is at most the coarse one's (see the
#: module docstring for what this costs in tightness).  :func:`solve_bound`'s own defaults
#: are the plain problem; ``--fine-proximal 0 --fine-ipopt-options '{}'`` gives it here.
CLI_COARSE_MAX_ITER = 400
CLI_FINE_PROXIMAL = 1.0
CLI_FINE_IPOPT_OPTIONS = {"mu_strategy": "monotone", "mu_init": 1e-6, "bound_push": 1e-6, "bound_frac": 1e-6,
                          "bound_mult_init_method": "mu-based"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="env id, e.g. Puma560Fault-v0")
    parser.add_argument("--env-kwargs", default=None, help="JSON object of env arguments, e.g. '{\"action_limits\": \"puma\"}'")
    parser.add_argument("--duration", type=float, default=None, help="horizon, s (default: the env's)")
    parser.add_argument("--dt", type=float, default=0.01, help="shooting interval, s (default 0.01)")
    parser.add_argument("--substeps", type=int, default=1, help="RK4 steps per interval (default 1)")
    parser.add_argument("--coarse-dt", type=float, default=0.04,
                        help="first solve on this coarser grid, then on --dt from its solution (default 0.04; 0: off)")
    parser.add_argument("--tol", type=float, default=1e-8, help="IPOPT tol (default 1e-8)")
    parser.add_argument("--max-iter", type=int, default=300, help="IPOPT max_iter (default 300)")
    parser.add_argument("--coarse-max-iter", type=int, default=CLI_COARSE_MAX_ITER,
                        help=f"IPOPT max_iter on the coarse grid (default {CLI_COARSE_MAX_ITER})")
    parser.add_argument("--mu-strategy", default="adaptive", choices=("adaptive", "monotone"),
                        help="IPOPT's barrier update (default adaptive)")
    parser.add_argument("--ipopt-options", default=None,
                        help="JSON object of further IPOPT options for every solve, e.g. '{\"acceptable_iter\": 5}'")
    parser.add_argument("--fine-ipopt-options", default=json.dumps(CLI_FINE_IPOPT_OPTIONS),
                        help="JSON object of IPOPT options for the fine solve only (after the --coarse-dt one; "
                             f"default {json.dumps(CLI_FINE_IPOPT_OPTIONS)}; '{{}}': none)")
    parser.add_argument("--regularisation", type=float, default=0.0,
                        help="weight of the mean squared torque change (over the limits) added to the solver's "
                             "objective (default 0); the reported errors are the tracking error alone")
    parser.add_argument("--fine-proximal", type=float, default=CLI_FINE_PROXIMAL,
                        help="weight of the mean squared distance (over the limits) of the fine solve's torques to "
                             f"the coarse solve's, added to the fine solve's objective (default {CLI_FINE_PROXIMAL}; "
                             "0: none)")
    parser.add_argument("--seed", type=int, default=0, help="env reset seed (default 0)")
    parser.add_argument("--warm-start", default="ctc", choices=("ctc", "reference"), help="initial guess (default ctc)")
    parser.add_argument("--out", default=None, help="write the JSON here (default: stdout)")
    parser.add_argument("--trajectory", default=None, help="also write the optimal t, q, qd, u to this .npz")
    from .cli import add_progress_argument

    add_progress_argument(parser, default=False)  # the CTC warm-start run's bar; -v shows IPOPT's iterations


def main(args: argparse.Namespace) -> int:
    from . import io
    from .run import _parse_env_kwargs

    kwargs = _parse_env_kwargs(args.env_kwargs)
    opts = {}
    for flag in ("ipopt_options", "fine_ipopt_options"):
        text = getattr(args, flag)
        try:
            opts[flag] = (json.loads(text) or None) if text else None
        except json.JSONDecodeError as exc:
            raise ValueError(f"bound: --{flag.replace('_', '-')} must be a JSON object: {exc}") from None
        if opts[flag] is not None and not isinstance(opts[flag], dict):
            raise ValueError(f"bound: --{flag.replace('_', '-')} must be a JSON object, got {text!r}")
    out = solve_bound(args.env, kwargs, duration=args.duration, dt=args.dt, substeps=args.substeps, tol=args.tol,
                      max_iter=args.max_iter, seed=args.seed, warm_start=args.warm_start,
                      verbose=getattr(args, "verbose", 0) >= 1, progress=bool(args.progress),
                      coarse_dt=args.coarse_dt or None, coarse_max_iter=args.coarse_max_iter,
                      return_trajectory=bool(args.trajectory), mu_strategy=args.mu_strategy,
                      regularisation=args.regularisation, fine_proximal=args.fine_proximal,
                      **opts)
    traj = out.pop("trajectory", None)
    if args.trajectory:
        buf = __import__("io").BytesIO()
        np.savez_compressed(buf, **traj)
        io.atomic_write_bytes(args.trajectory, buf.getvalue())
    if args.out:
        io.atomic_write_json(args.out, out)
        s = out["solver"]
        print(f"wrote {args.out}: mse_sum {out['mse_sum']:.6g} rad^2, rmse {out['rmse']} rad, {s['status']} "
              f"in {s['iterations']} iterations, {s['solve_s']:.1f} s", file=sys.stderr)
    else:
        print(json.dumps(io.to_jsonable(out), indent=2, allow_nan=False))
    return 0 if out["solver"]["success"] else 1
