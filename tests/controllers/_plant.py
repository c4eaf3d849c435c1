"""A minimal stand-alone plant for closed-loop tests of the controllers (no envs dependency
beyond ``envs.model.load_model``): the paper's Section V scenario.

* reference (70), read as ``q_d = [cos(πt/5) − 1, cos(πt/5 + π/2), sin(πt/5 + π/2) − 1]``;
* friction (68) and load disturbance (69) as a generalised force ``−F(q, q̇) − τ_d(t)``;
* faults (71) at actuator level ``τ_c = Γτ + Δτ``: bias φ1 on joint 1 from 20 s, gains
  0.15 and 0.7 on joints 2 and 3 from 30 s.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from puma560.envs.model import load_model

W = math.pi / 5.0


def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_d, q̇_d, q̈_d of (70) at time t."""
    c, s = math.cos(W * t), math.sin(W * t)
    q = np.array([c - 1.0, -s, c - 1.0])
    qd = np.array([-W * s, -W * c, -W * s])
    qdd = np.array([-W * W * c, W * W * s, -W * W * c])
    return q, qd, qdd


def friction(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """F(q, q̇) of (68), N m."""
    return np.array(
        [
            0.5 * qd[0] + math.sin(3 * q[0]) + 0.5 * math.sin(qd[0]),
            1.3 * qd[1] - 1.8 * math.sin(2 * q[0]) + 1.1 * math.sin(qd[1]),
            -1.8 * qd[2] - 2 * math.sin(q[2]) + 0.15 * math.sin(qd[2]),
        ]
    )


def load_disturbance(t: float) -> np.ndarray:
    """τ_d(t) of (69), N m."""
    c, s = math.cos(t), math.sin(t)
    return np.array([2 * c + 2 * s, 1.5 * c * c + 2 * c, 3 * s - 2 * s * c])


def simulate(controller, duration: float, *, disturbances: bool = True, faults: bool = False, dt: float = 1e-3):
    """Run ``controller`` on the 3-joint arm; returns ``(t, q, q_d, u)`` arrays."""
    m = load_model(3, timestep=dt, joint_limits=False)  # (70) leaves qlim on joint 2
    d = mujoco.MjData(m)
    q0, qd0, _ = reference(0.0)
    d.qpos[:] = q0
    d.qvel[:] = qd0
    steps = int(round(duration / dt))
    ts = np.arange(steps) * dt
    Q = np.zeros((steps, 3))
    QD = np.zeros((steps, 3))
    U = np.zeros((steps, 3))
    start = True
    for k in range(steps):
        t = ts[k]
        qr, qdr, qddr = reference(t)
        obs = np.concatenate([d.qpos, d.qvel, qr, qdr, qddr])
        u, _ = controller.predict(obs, episode_start=np.array([start]))
        start = False
        tau = u.copy()
        if faults:
            if t >= 20.0:
                q, qd = d.qpos, d.qvel
                tau[0] += 20 * math.sin(q[0] * q[1]) + 14 * math.cos(qd[0] * q[1]) + 12 * math.cos(qd[0] * qd[1])
            if t >= 30.0:
                tau[1] *= 0.15
                tau[2] *= 0.7
        d.ctrl[:] = tau
        d.qfrc_applied[:] = -(friction(d.qpos, d.qvel) + load_disturbance(t)) if disturbances else 0.0
        Q[k] = d.qpos
        QD[k] = qr
        U[k] = u
        mujoco.mj_step(m, d)
        if not np.all(np.isfinite(d.qpos)) or np.abs(d.qpos).max() > 1e3:
            return ts[: k + 1], Q[: k + 1], QD[: k + 1], U[: k + 1]
    return ts, Q, QD, U


def rmse(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean((q - q_d) ** 2, axis=0))
