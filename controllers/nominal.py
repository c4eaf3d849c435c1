"""The nominal robot model a controller is allowed to know: M(q), C(q, q̇)q̇, G(q).

In the paper's notation (8): ``Λ = M⁻¹(q)`` and ``f(x1, x2) = M⁻¹(q)(−C(q, q̇)q̇ − G(q))``,
so every ``Λ⁻¹(·)`` of the laws is ``M(q)(·)`` and ``Λu + f = M⁻¹(u − C q̇ − G)``.

The quantities are computed from ``models/puma560.xml`` (via :func:`envs.model.load_model`)
on the controller's **own** ``MjData``, never on the plant's.  There is no friction,
load disturbance or fault in them.  For robustness studies a deliberate model error can be
requested:

* ``payload_kg``: a point mass at the origin of the last body (``link6``, the flange);
* ``inertia_scale``: every link mass, link inertia and motor armature multiplied by this
  factor (so M, C q̇ and G all scale by it exactly); ``1.1`` = +10 %.

Cost: per env one ``mj_kinematics + mj_comPos + mj_crb + mj_comVel + mj_rne`` (about 3 µs
for the 3-joint arm); the batch is a loop over envs on one ``MjData``.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["NominalModel"]


class NominalModel:
    """M(q), C(q, q̇)q̇ + G(q) and G(q) of the nominal PUMA 560, batched.

    Parameters
    ----------
    active_joints : {3, 6}
    payload_kg : float, >= 0
        Extra point mass at the flange (deliberate model error).
    inertia_scale : float, > 0
        Factor on every mass, inertia and armature (deliberate model error).

    Examples
    --------
    >>> import numpy as np
    >>> nom = NominalModel(3)
    >>> M, b = nom.dynamics(np.zeros((1, 3)), np.zeros((1, 3)))
    >>> M.shape, b.shape
    ((1, 3, 3), (1, 3))
    """

    def __init__(self, active_joints: int = 3, *, payload_kg: float = 0.0, inertia_scale: float = 1.0):
        from envs.model import load_model, model_xml

        payload_kg = float(payload_kg)
        inertia_scale = float(inertia_scale)
        if not (np.isfinite(payload_kg) and payload_kg >= 0):
            raise ValueError(f"payload_kg must be a finite mass >= 0 kg, found {payload_kg!r}")
        if not (np.isfinite(inertia_scale) and inertia_scale > 0):
            raise ValueError(f"inertia_scale must be a finite factor > 0, found {inertia_scale!r}")
        if payload_kg > 0:
            spec = mujoco.MjSpec.from_string(model_xml(active_joints))
            flange = spec.body("link6")
            body = flange.add_body(name="payload")
            body.mass = payload_kg
            body.inertia = [1e-9, 1e-9, 1e-9]
            body.explicitinertial = True
            self.model = spec.compile()
        else:
            self.model = load_model(active_joints)
        m = self.model
        if inertia_scale != 1.0:
            m.body_mass[:] *= inertia_scale
            m.body_inertia[:] *= inertia_scale
            m.dof_armature[:] *= inertia_scale
        self.n = m.nv
        self.payload_kg = payload_kg
        self.inertia_scale = inertia_scale
        self.data = mujoco.MjData(m)
        self._M = np.zeros((self.n, self.n))
        self._b = np.zeros(self.n)

    def _one(self, q: np.ndarray, qd: np.ndarray) -> None:
        m, d = self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, self._b)
        mujoco.mj_fullM(m, d, self._M)

    def dynamics(self, q, qd, M_out=None, bias_out=None):
        """``M(q)`` ``(batch, n, n)`` and ``C(q, q̇)q̇ + G(q)`` ``(batch, n)``.

        ``q``, ``qd``: ``(batch, n)`` (rad, rad/s).  ``M_out``/``bias_out`` are filled
        in place when given.
        """
        q = np.asarray(q, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        batch = q.shape[0]
        if M_out is None:
            M_out = np.empty((batch, self.n, self.n))
        if bias_out is None:
            bias_out = np.empty((batch, self.n))
        for i in range(batch):
            self._one(q[i], qd[i])
            M_out[i] = self._M
            bias_out[i] = self._b
        return M_out, bias_out

    def mass_matrix(self, q) -> np.ndarray:
        """``M(q)``, ``(batch, n, n)``, kg m² (includes the motor armature)."""
        q = np.atleast_2d(q)
        return self.dynamics(q, np.zeros_like(q))[0]

    def bias(self, q, qd) -> np.ndarray:
        """``C(q, q̇)q̇ + G(q)``, ``(batch, n)``, N m."""
        return self.dynamics(np.atleast_2d(q), np.atleast_2d(qd))[1]

    def gravity(self, q) -> np.ndarray:
        """``G(q)``, ``(batch, n)``, N m."""
        q = np.atleast_2d(q)
        return self.dynamics(q, np.zeros_like(q))[1]
