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

Fast path (``active_joints=3``).  M(q), G(q) and C(q, q̇)q̇ are computed from
``models/puma560.xml`` on the controller's own ``MjData``: an exact trigonometric
regressor is identified at construction and checked against ``MjData``.  Joint 1's axis
is vertical, so nothing depends on ``q1``; every entry of ``M`` and ``G`` is a
trigonometric polynomial of ``(q2, q3)`` of degree <= 2 in each angle, and ``C(q, q̇)q̇``
(the Christoffel symbols of ``M``) is a quadratic form in ``q̇`` whose coefficients are
in the same span.  So, with the features ``φ(q) = [cos, sin](a q2 + b q3)`` for
``a ∈ {0, 1, 2}``, ``b ∈ {−2, …, 2}`` and the monomials ``m(q̇) = [1, q̇_j q̇_k (j <= k)]``::

    [vec M(q), C(q, q̇)q̇ + G(q)] = (φ(q) ⊗ m(q̇)) A

with a constant matrix ``A``.  ``A`` is fitted by least squares on configurations
sampled from the controller's own (possibly modified: ``payload_kg``, ``inertia_scale``)
model, then checked at fresh random states; unless the fit reproduces ``mj_fullM`` and
``mj_rne`` to 1e-10 (relative) the fast path is disabled and the ``MjData`` loop is used.
For a batch this is one compiled loop over the envs instead of a loop of MuJoCo calls
(:meth:`NominalModel.fast`): per env :func:`regressor_dynamics` (the features by angle
addition), with the arrays of :meth:`NominalModel.regressor_arrays`; the laws' compiled step
(:mod:`controllers.compiled`) calls the same function.

Reference path (always used for ``active_joints=6``): per env one ``mj_kinematics +
mj_comPos + mj_crb + mj_comVel + mj_rne`` (about 3 µs for the 3-joint arm), a loop over
envs on one ``MjData`` (:meth:`NominalModel.dynamics_reference`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ._compile import jit

__all__ = ["NominalModel", "regressor_dynamics"]

#: Fitted regressors ``A`` by ``(n, payload_kg, inertia_scale)`` (the fit is deterministic;
#: each instance still checks it against its own ``MjData``).
_FIT_CACHE: dict[tuple[int, float, float], np.ndarray] = {}


def _solve(G: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``G^-1 B`` by Gaussian elimination with partial pivoting, in elementwise numpy.

    LAPACK's solve may split its work over threads and so round differently with
    another thread count; this one gives the same bits on every machine.
    """
    A = np.concatenate([G, B], axis=1).astype(np.float64, copy=True)
    n = G.shape[0]
    for k in range(n):
        p = k + int(np.argmax(np.abs(A[k:, k])))
        if p != k:
            A[[k, p]] = A[[p, k]]
        A[k] /= A[k, k]
        factors = A[:, k].copy()
        factors[k] = 0.0
        A -= factors[:, None] * A[k][None, :]
    return A[:, n:]


@jit
def regressor_dynamics(q, qd, ab, is_cos, A, mono_j, mono_k, xx, coef, Y, M, bias):
    """``M(q)`` and ``C q̇ + G`` of one env from the exact regressor (module docstring), into
    ``M`` ``(n, n)`` and ``bias`` ``(n,)``; ``xx``, ``coef``, ``Y`` are scratch.

    ``ab``, ``is_cos``, ``A``, ``mono_j``, ``mono_k``: :meth:`NominalModel.regressor_arrays`.
    The features ``cos/sin(a q2 + b q3)`` are formed by angle addition from ``e^{i q2}``,
    ``e^{i q3}``; ``A`` ``(F, 7, n² + n)`` holds the regressor's nonzero rows (monomials
    ``1, q̇_j q̇_k``).
    """
    c2, s2, c3, s3 = math.cos(q[1]), math.sin(q[1]), math.cos(q[2]), math.sin(q[2])
    # e^{i a q2}, a = 0, 1, 2 and e^{i b q3}, b = -2..2
    r2 = (1.0, c2, c2 * c2 - s2 * s2)
    i2 = (0.0, s2, 2.0 * c2 * s2)
    c33, s33 = c3 * c3 - s3 * s3, 2.0 * c3 * s3
    r3 = (c33, c3, 1.0, c3, c33)
    i3 = (-s33, -s3, 0.0, s3, s33)
    nm = A.shape[1]
    xx[0] = 1.0
    for m in range(1, nm):
        xx[m] = qd[mono_j[m]] * qd[mono_k[m]]
    for f in range(A.shape[0]):
        a, b = ab[f, 0], ab[f, 1] + 2
        re = r2[a] * r3[b] - i2[a] * i3[b]
        phi = re if is_cos[f] else r2[a] * i3[b] + i2[a] * r3[b]
        for m in range(nm):
            coef[f * nm + m] = phi * xx[m]
    Y[:] = 0.0
    A2 = A.reshape(A.shape[0] * nm, A.shape[2])
    for fm in range(A2.shape[0]):
        cf = coef[fm]
        for y in range(A2.shape[1]):
            Y[y] += cf * A2[fm, y]
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = Y[i * n + j]
        bias[i] = Y[n * n + i]


@jit
def _regressor_batch(q, qd, ab, is_cos, A, mono_j, mono_k, M, bias):
    """:func:`regressor_dynamics` for every env of ``q``, ``qd`` ``(batch, n)``, into ``M``, ``bias``."""
    nm = A.shape[1]
    xx = np.empty(nm)
    coef = np.empty(A.shape[0] * nm)
    Y = np.empty(A.shape[2])
    for b in range(q.shape[0]):
        regressor_dynamics(q[b], qd[b], ab, is_cos, A, mono_j, mono_k, xx, coef, Y, M[b], bias[b])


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

    #: up to this batch size :meth:`dynamics` makes MuJoCo calls (about 5 us per env), above it
    #: it uses the regressor (about 1 us per env, compiled); kept at 2, where the numpy
    #: regressor this replaced stopped being cheaper, so the numbers of single-env runs stay
    #: MuJoCo's (the golden runs)
    MUJOCO_BATCH_MAX = 2

    def __init__(self, active_joints: int = 3, *, payload_kg: float = 0.0, inertia_scale: float = 1.0):
        from puma560.envs.model import load_model, model_xml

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
        self.regressor_error = float("nan")
        self.data = mujoco.MjData(m)
        self._M = np.zeros((self.n, self.n))
        self._b = np.zeros(self.n)
        self.regressor = self._identify() if self.n == 3 else None
        self._regressor_arrays = self._pack_regressor() if self.regressor is not None else None

    # -- exact trigonometric regressor (3 joints) -----------------------------------------
    def _features(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``φ(q) ⊗ x ⊗ x`` with ``x = [1, q̇]``, ``(batch, F (n + 1)²)`` (used for the fit)."""
        phi = np.sin(np.einsum("bj,jf->bf", q, self._freq) + self._phase)  # (batch, F): cos via the +π/2 phase
        x = np.concatenate([np.ones((q.shape[0], 1)), qd], axis=1)
        xx = x[:, :, None] * x[:, None, :]
        return (phi[:, :, None] * xx.reshape(q.shape[0], 1, -1)).reshape(q.shape[0], -1)

    def fast(self, q: np.ndarray, qd: np.ndarray, M_out=None, bias_out=None) -> tuple[np.ndarray, np.ndarray]:
        """``M(q)`` and ``C q̇ + G`` by the regressor (``regressor`` must exist), per env by
        :func:`regressor_dynamics` (the compiled regressor the laws' step uses).

        ``q``, ``qd``: float64 ``(batch, 3)``; no validation (the controllers' hot path).
        ``M_out``/``bias_out`` are filled in place when given, else fresh arrays.
        """
        batch = q.shape[0]
        if M_out is None:
            M_out = np.empty((batch, self.n, self.n))
        if bias_out is None:
            bias_out = np.empty((batch, self.n))
        _regressor_batch(np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(qd, dtype=np.float64),
                         *self._regressor_arrays, M_out, bias_out)
        return M_out, bias_out

    def _identify(self) -> np.ndarray | None:
        """Fit ``A`` (see the module docstring) on this model; None if it is not exact."""
        n = self.n
        pairs = [(0, 0)] + [(a, b) for a in (0, 1, 2) for b in range(-2, 3) if (a, b) > (0, 0)]
        freq, phase = [], []
        for a, b in pairs:
            for ph in ((np.pi / 2,) if (a, b) == (0, 0) else (np.pi / 2, 0.0)):  # cos, sin
                freq.append([0.0, a, b])
                phase.append(ph)
        self._freq = np.array(freq).T  # (3, F)
        self._phase = np.array(phase)
        F, nx = len(phase), n + 1
        # monomials of m(q̇): 1 and q̇_j q̇_k (j <= k), as entries of x ⊗ x, x = [1, q̇]
        self._monomials = [(j, k) for j in range(n) for k in range(j, n)]
        mono = [0] + [(j + 1) * nx + (k + 1) for j, k in self._monomials]
        cols = np.array([f * nx * nx + m for f in range(F) for m in mono])
        rng = np.random.default_rng(20240560)

        def sample(count):
            q = rng.uniform(-np.pi, np.pi, size=(count, n))
            qd = rng.uniform(-3.0, 3.0, size=(count, n))
            M, b = self.dynamics_reference(q, qd)
            return q, qd, np.concatenate([M.reshape(count, n * n), b], axis=1)

        key = (n, self.payload_kg, self.inertia_scale)
        A = _FIT_CACHE.get(key)
        if A is None:
            q, qd, Y = sample(4 * len(cols))
            X = self._features(q, qd)[:, cols]
            # normal equations (the features are well conditioned on random samples; the
            # fit is checked below on this instance's own MjData, so an inexact solve
            # cannot go unnoticed)
            # einsum, not BLAS: a threaded BLAS sums in an order that depends on the thread
            # count, and the fit must be bit-identical on every machine (determinism)
            A = np.zeros((F * nx * nx, Y.shape[1]))
            G = np.einsum("ki,kj->ij", X, X)
            Ac = _solve(G, np.einsum("ki,kj->ij", X, Y))
            resid = Y - np.einsum("ki,ij->kj", X, Ac)
            Ac += _solve(G, np.einsum("ki,kj->ij", X, resid))  # one step of iterative refinement
            A[cols] = Ac
            A.flags.writeable = False
            _FIT_CACHE[key] = A
        q, qd, Y = sample(100)
        err = np.abs(self._features(q, qd) @ A - Y).max()
        self.regressor_error = float(err / np.abs(Y).max())
        if not self.regressor_error <= 1e-10:
            return None
        return A

    def regressor_arrays(self) -> tuple[np.ndarray, ...] | None:
        """``(ab, is_cos, A, mono_j, mono_k)`` of :func:`regressor_dynamics`, or None without an
        exact regressor (6 joints, or an inexact fit).

        ``ab[f] = (a, b)`` and ``is_cos[f]`` name feature ``f`` (``cos`` or ``sin(a q2 + b q3)``),
        ``A[f, m]`` is the row of ``A`` for feature ``f`` and monomial ``m`` (``1``, then
        ``q̇_j q̇_k`` with ``j = mono_j[m] <= k = mono_k[m]``).
        """
        return self._regressor_arrays

    def _pack_regressor(self) -> tuple[np.ndarray, ...]:
        freq, phase = self._freq, self._phase  # (3, F), (F,): features sin(a q2 + b q3 + phase)
        assert np.all(freq[0] == 0.0)  # joint 1's axis is vertical: nothing depends on q1
        ab = np.ascontiguousarray(freq[1:].T.astype(np.int64))
        is_cos = phase != 0.0  # phase π/2: cos
        n, nx = self.n, self.n + 1
        pairs = self._monomials  # q̇_j q̇_k (j <= k), after the constant 1
        mono = [0] + [(j + 1) * nx + (k + 1) for j, k in pairs]  # entries of x ⊗ x, x = [1, q̇]
        mono_j = np.array([0] + [j for j, _ in pairs], dtype=np.int64)
        mono_k = np.array([0] + [k for _, k in pairs], dtype=np.int64)
        A = self.regressor.reshape(len(phase), nx * nx, n * n + n)
        return ab, is_cos, np.ascontiguousarray(A[:, mono, :]), mono_j, mono_k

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
        in place when given.  Uses the exact regressor (:meth:`fast`) when it was identified
        and the batch is larger than :attr:`MUJOCO_BATCH_MAX`, else :meth:`dynamics_reference`;
        the two agree to about 1e-14 relative.
        """
        q = np.asarray(q, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        batch = q.shape[0]
        if self.regressor is None or batch <= self.MUJOCO_BATCH_MAX:
            return self.dynamics_reference(q, qd, M_out, bias_out)
        if M_out is None:
            M_out = np.empty((batch, self.n, self.n))
        if bias_out is None:
            bias_out = np.empty((batch, self.n))
        return self.fast(q, qd, M_out, bias_out)

    def dynamics_reference(self, q, qd, M_out=None, bias_out=None):
        """As :meth:`dynamics`, by MuJoCo calls on the own ``MjData``, one env at a time."""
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
