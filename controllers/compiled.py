"""The step of the ISMC family, ISMC, FISMC, FISMC-DO and AFISMC-DO, as one compiled composition.

What.  :func:`family_step` is one control period of (16)–(21) (the surface, the integral
of σ and the anti-windup) composed with the compiled paper pieces, each one function in
its own module:

==================================  ===========================================  ============
piece                               function                                     module
==================================  ===========================================  ============
``M(q)``, ``C q̇ + G`` (regressor)    :func:`regressor_dynamics`                   ``nominal``
memberships (24)                    :func:`normalised_memberships`               ``fuzzy``
FLS output ``Ŵᵀψ`` (11), law (60)    :func:`fls_output`, :func:`fls_update`       ``fuzzy``
Butterworth ``H_L`` (25)            :func:`butterworth_step`                     ``filters``
disturbance observer (34)           :func:`observer_start`, :func:`observer_estimate`,
                                    :func:`observer_update`                      ``observer``
super-twisting (48)–(49)            :func:`super_twisting_output`,
                                    :func:`super_twisting_update`                ``super_twisting``
==================================  ===========================================  ============

Each law is a configuration of the same step (:class:`FamilyKernel` reads it from the
class): ``use_fls`` (FISMC and on), ``use_do`` (FISMC-DO and on) and ``switching`` (``(ρ + ν)
sign σ`` of (21), (30), (45), or the super-twisting law (48)–(49) of AFISMC-DO).  ISMC is
the step with neither FLS nor DO.  There is no other implementation in the package; the
tests hold the step against literal per-equation oracles (``tests/controllers/oracles.py``).

Why compiled.  A numpy composition spent a single-env call of AFISMC-DO (85 µs) almost
entirely on the overhead of ~80 small numpy operations, and a 64-env call (450 µs) on passes
over temporaries of the 729-rule FLS; compiled, one loop over the envs and joints, it is
about 7.5 µs for one env and 181 µs for 64 (``puma560 perf``; of the 2.8 µs per env, the
regressor takes about 1.1, the 81 exponentials of the memberships 0.5 and the 2,187 weights
0.85).  The FLS weights are updated literally by (60) every step, ``Ŵ ← d Ŵ + c ψ`` (the
weights of one joint stay in L1).

State layout.  Per env and joint, the scalars of the law are the slots of
``state[b, i, :]`` (``S0`` ... ``WEQ`` below); the FLS weights are ``V[b, i, c, 9a + b']``
for rule ``(a, b', c)`` (:mod:`controllers.fuzzy`).  The signals of a step go to
``out[b, slot, i]`` (``U`` ... ``UF`` below).

Numba's cache keys a function on its own source file only, so the machine code of
:func:`family_step` (which inlines the pieces) would outlive an edit of a piece's module:
the step is built by :func:`_make_family_step` with a digest of those modules' sources as a
closure constant, which is part of numba's cache key.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numba
import numpy as np

from ._compile import jit, sign
from .filters import butterworth2_coefficients, butterworth_step, first_order_alpha
from .fuzzy import euler_coefficients, fls_output, fls_update, input_scaling, normalised_memberships
from .nominal import regressor_dynamics
from .observer import observer_estimate, observer_start, observer_update
from .super_twisting import super_twisting_output, super_twisting_update

__all__ = ["family_step", "FamilyKernel", "STATE_SLOTS", "SIGNAL_SLOTS", "SWITCH_SIGN", "SWITCH_SUPER_TWISTING"]

# state[b, i, slot]
S0, INTEGRAL, Z1, Z2, UF_NEXT, P_DO, XI, K_S, RHO_S, DELTA_S, WEQ = range(11)
STATE_SLOTS = ("s0", "integral", "z1", "z2", "u_f_next", "p", "xi", "k_s", "rho_s", "delta_s", "w_eq")
# out[b, slot, i]
U, SIGMA, S, U0, US, FLS, DHAT, UF, U_NOMINAL, U_FLS, U_DO = range(11)
SIGNAL_SLOTS = ("u", "sigma", "s", "u0", "us", "fls_output", "disturbance_estimate", "u_f", "u_nominal", "u_fls", "u_do")
# per-joint parameters, joint_params[i, slot]
J_LAM, J_K1, J_K2, J_FLS_GAIN, J_FLS_DECAY, J_SWITCH_GAIN, J_MU1 = range(7)
# scalar parameters
C_DT, C_V0, C_V1, C_RHO0, C_BETA_S, C_ALPHA_WEQ, C_B0, C_B1, C_B2, C_A1, C_A2 = range(11)

#: switching terms: (ρ + ν) sign σ, as (21), (30), (45) ...
SWITCH_SIGN = 0
#: ... or the adaptive dual-layer super-twisting law (48)–(49)
SWITCH_SUPER_TWISTING = 1

#: the modules whose compiled functions the step inlines (see the module docstring)
_PIECES = ("_compile.py", "filters.py", "fuzzy.py", "nominal.py", "observer.py", "super_twisting.py")


def _pieces_digest() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in _PIECES:
        h.update((here / name).read_bytes())
    return h.hexdigest()


@jit
def _solve_spd(M, rhs, L, x):
    """``x = M⁻¹ rhs`` for a symmetric positive-definite ``M`` (Cholesky; ``L`` is scratch)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = math.sqrt(acc) if i == j else acc / L[j, j]
    for i in range(n):  # L y = rhs
        acc = rhs[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


def _make_family_step(pieces_digest: str):
    """:func:`family_step`, with ``pieces_digest`` in its closure (numba's cache key)."""

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def family_step(obs, use_regressor, ab, is_cos, A, mono_j, mono_k, M_in, bias_in,
                    use_fls, use_do, switching, joint_params, consts, K_o, anti_windup, limits, z_offset, z_gain,
                    fresh, state, V, out):
        """One control period of ISMC / FISMC / FISMC-DO / AFISMC-DO for every env of ``obs``.

        ISMC (16)–(21) with, when ``use_fls``, the FLS (24), (11), (60) on the inputs
        ``Z_i = [q_i, q̇_i, u_f_i]`` scaled as ``(Z − z_offset) z_gain``
        (:func:`controllers.fuzzy.input_scaling`) and the Butterworth ``u_f`` (25); when
        ``use_do``, the DO (34); the switching term ``switching`` (:data:`SWITCH_SIGN`:
        ``joint_params[:, J_SWITCH_GAIN] sign σ``; :data:`SWITCH_SUPER_TWISTING`: (48)–(49)).
        ``M(q)``, ``C q̇ + G`` come from the regressor when ``use_regressor``, else from
        ``M_in``, ``bias_in`` ``(batch, n, n)``, ``(batch, n)``.  ``anti_windup``: the schemes of
        :mod:`controllers.ismc` and :mod:`controllers.fismc` with the actuator ``limits`` ``(n,)``.
        Updates ``fresh``, ``state``, ``V`` in place and writes the torques and signals to ``out``.
        """
        if pieces_digest == "":  # never: the digest only keys the cache
            return
        B = obs.shape[0]
        n = obs.shape[1] // 5
        dt = consts[C_DT]
        b0, b1, b2, a1, a2 = consts[C_B0], consts[C_B1], consts[C_B2], consts[C_A1], consts[C_A2]
        M = np.empty((n, n))
        bias = np.empty(n)
        nm = A.shape[1]
        xx = np.empty(nm)
        coef = np.empty(A.shape[0] * nm)
        Y = np.empty(A.shape[2])
        mus = np.empty((n, 3, 9))
        pairs = np.empty((n, 81))
        t = np.empty(81)
        excess = np.zeros(n)
        corr = np.zeros(n)
        L = np.empty((n, n))
        e = np.empty(n)
        ed = np.empty(n)
        s = np.empty(n)
        e2 = np.empty(n)
        a_nom = np.empty(n)
        a0 = np.empty(n)
        v = np.empty(n)
        a_total = np.empty(n)
        dhat = np.zeros(n)
        p_do = np.empty(n)
        for env in range(B):
            q = obs[env, :n]
            qd = obs[env, n : 2 * n]
            q_d = obs[env, 2 * n : 3 * n]
            qd_d = obs[env, 3 * n : 4 * n]
            qdd_d = obs[env, 4 * n :]
            st = state[env]
            o = out[env]
            if use_regressor:
                regressor_dynamics(q, qd, ab, is_cos, A, mono_j, mono_k, xx, coef, Y, M, bias)
            else:
                M[:, :] = M_in[env]
                bias[:] = bias_in[env]
            for i in range(n):
                e[i] = q[i] - q_d[i]  # e1 (52)
                ed[i] = qd[i] - qd_d[i]
                s[i] = ed[i] + joint_params[i, J_LAM] * e[i]  # (16)
            if use_do:
                for i in range(n):
                    p_do[i] = st[i, P_DO]
            if fresh[env]:
                for i in range(n):
                    st[i, S0] = s[i]
                if use_do:  # p(0) = −K_o s(0), so Δ̂(0) = 0 (34)
                    observer_start(K_o, s, p_do)
                fresh[env] = False
            if use_do:  # Δ̂ = p + K_o s (34)
                observer_estimate(K_o, p_do, s, dhat)
            for i in range(n):
                jp = joint_params[i]
                fls = 0.0
                if use_fls:  # FLS (24): Z_i = [q_i, q̇_i, u_f_i] (scaled), u_f of u[0..k−1] (25)
                    mu = mus[i]
                    normalised_memberships((q[i] - z_offset[i, 0]) * z_gain[i, 0], mu[0])
                    normalised_memberships((qd[i] - z_offset[i, 1]) * z_gain[i, 1], mu[1])
                    uf = st[i, UF_NEXT]
                    o[UF, i] = uf
                    normalised_memberships((uf - z_offset[i, 2]) * z_gain[i, 2], mu[2])
                    fls = fls_output(V[env, i], mu[0], mu[1], mu[2], pairs[i], t)
                o[FLS, i] = fls
                e2[i] = ed[i] + jp[J_K1] * e[i]  # e2 = q̇ − α1, α1 = −K1 e1 + q̇_d (52), (54)
                o[DHAT, i] = dhat[i]
                a_nom[i] = -jp[J_K1] * ed[i] + qdd_d[i] - e[i] - jp[J_K2] * e2[i]  # α̇1 − e1 − K2 e2
                a0[i] = a_nom[i] - fls - dhat[i]  # Λu0 + f, (59)
                sigma = s[i] - st[i, S0] - st[i, INTEGRAL]  # (18) / (27) / (42)
                o[SIGMA, i] = sigma
                o[S, i] = s[i]
                if switching == SWITCH_SUPER_TWISTING:  # v = μ1 |σ|^{1/2} sign σ + ξ (48)
                    v[i] = super_twisting_output(jp[J_MU1], sigma, st[i, XI])
                else:  # (21) / (30) / (45)
                    v[i] = jp[J_SWITCH_GAIN] * sign(sigma)
            saturated = False
            for i in range(n):
                u0 = 0.0
                us = 0.0
                un = 0.0
                uw = 0.0
                ud = 0.0
                for j in range(n):
                    u0 += M[i, j] * a0[j]
                    us += M[i, j] * v[j]
                    un += M[i, j] * a_nom[j]
                    uw += M[i, j] * o[FLS, j]
                    ud += M[i, j] * o[DHAT, j]
                u0 += bias[i]
                o[U0, i] = u0
                o[US, i] = -us  # u_s = −Λ⁻¹ v
                o[U_NOMINAL, i] = un + bias[i]  # Λ⁻¹(−f + α̇1 − e1 − K2 e2)
                o[U_FLS, i] = -uw  # −Λ⁻¹ Ŵᵀψ
                o[U_DO, i] = -ud  # −Λ⁻¹ Δ̂
                u = u0 - us
                o[U, i] = u
                excess[i] = 0.0
                if anti_windup and abs(u) > limits[i]:
                    excess[i] = u - min(max(u, -limits[i]), limits[i])
                    saturated = True
            if saturated:  # anti-windup: Λ(sat(u) − u) = −M⁻¹ (u − sat(u)) into (42) and (34)
                _solve_spd(M, excess, L, corr)
            for i in range(n):
                jp = joint_params[i]
                u = o[U, i]
                lam_ed = jp[J_LAM] * ed[i]
                # integrand Λu0 + Π = α̇1 − e1 − K2 e2 + λė − ẍ_d (the FLS and DO terms cancel)
                # Γ̂ + Δ̂ of (34) = a_nom − v + λė − ẍ_d
                fls_coef = jp[J_FLS_GAIN] * e2[i]
                if saturated:
                    st[i, INTEGRAL] += dt * (a_nom[i] + lam_ed - qdd_d[i] - corr[i])
                    a_total[i] = a_nom[i] - v[i] + lam_ed - qdd_d[i] - corr[i]
                    u = min(max(u, -limits[i]), limits[i])  # the applied sat(u)
                    if e2[i] * excess[i] < 0.0:  # conditional integration of (60)
                        fls_coef = jp[J_FLS_GAIN] * 0.0
                else:
                    st[i, INTEGRAL] += dt * (a_nom[i] + lam_ed - qdd_d[i])
                    a_total[i] = a_nom[i] - v[i] + lam_ed - qdd_d[i]
                if use_fls:
                    fls_update(V[env, i], mus[i, 2], pairs[i], jp[J_FLS_DECAY], fls_coef)  # (60) with e2_i
                    # Butterworth (25) of the applied u
                    y, st[i, Z1], st[i, Z2] = butterworth_step(u, st[i, Z1], st[i, Z2], b0, b1, b2, a1, a2)
                    st[i, UF_NEXT] = y
            if use_do:  # p ← p − dt K_o (Γ̂ + Δ̂) (34)
                observer_update(K_o, p_do, a_total, dt)
                for i in range(n):
                    st[i, P_DO] = p_do[i]
            if switching == SWITCH_SUPER_TWISTING:  # (48)–(49)
                for i in range(n):
                    st[i, XI], st[i, K_S], st[i, RHO_S], st[i, DELTA_S], st[i, WEQ] = super_twisting_update(
                        o[SIGMA, i], st[i, XI], st[i, K_S], st[i, RHO_S], st[i, WEQ], dt,
                        consts[C_V0], consts[C_V1], consts[C_RHO0], consts[C_BETA_S], consts[C_ALPHA_WEQ])

    return family_step


family_step = _make_family_step(_pieces_digest())


class FamilyKernel:
    """State, packed parameters and signals of :func:`family_step` for one controller.

    Built by :class:`~controllers.ismc.ISMC` (and subclasses) when their state is
    allocated; ``controller`` supplies ``params``, ``dt``, ``n``, ``nominal``, ``USE_FLS``,
    ``USE_DO``, whether the switching term is the super-twisting law (``SUPER_TWISTING``)
    and otherwise its gain (``_switch_gain()``).
    """

    def __init__(self, controller, batch: int):
        c, p, n = controller, controller.params, controller.n
        self.n, self.batch = n, batch
        self.nominal = c.nominal
        self.use_fls = bool(c.USE_FLS)
        self.use_do = bool(c.USE_DO)
        self.switching = SWITCH_SUPER_TWISTING if c.SUPER_TWISTING else SWITCH_SIGN
        jp = np.zeros((n, 7))
        jp[:, J_LAM], jp[:, J_K1], jp[:, J_K2] = p["lam"], p["K1"], p["K2"]
        consts = np.zeros(11)
        consts[C_DT] = c.dt
        self.z_offset, self.z_gain = np.zeros((n, 3)), np.ones((n, 3))
        if self.use_fls:
            jp[:, J_FLS_DECAY], jp[:, J_FLS_GAIN] = euler_coefficients(p["Gamma"], p["gamma"], c.dt)  # (60)
            bw, aw = butterworth2_coefficients(p["u_filter_cutoff_hz"], c.dt)
            consts[[C_B0, C_B1, C_B2, C_A1, C_A2]] = bw[0], bw[1], bw[2], aw[1], aw[2]
            self.z_offset, self.z_gain = input_scaling(p["fls_input_scaling"], n)
        jp[:, J_SWITCH_GAIN] = c._switch_gain() if self.switching == SWITCH_SIGN else 0.0
        jp[:, J_MU1] = p["mu1"] if self.switching == SWITCH_SUPER_TWISTING else 0.0
        self.joint_params = jp
        self.k_s0 = 0.0
        if self.switching == SWITCH_SUPER_TWISTING:
            consts[[C_V0, C_V1, C_RHO0, C_BETA_S]] = p["v0"], p["v1"], p["rho0"], p["beta_s"]
            consts[C_ALPHA_WEQ] = first_order_alpha(p["weq_time_constant_s"], c.dt)
            self.k_s0 = p["k_s0"]
        self.consts = consts
        self.K_o = np.array(p["K_o"], dtype=np.float64) if self.use_do else np.zeros((n, n))
        self.anti_windup = c._limits is not None  # anti_windup on and the limits known
        self.limits = np.array(c._limits, dtype=np.float64) if self.anti_windup else np.full(n, np.inf)
        arrays = self.nominal.regressor_arrays()
        self.use_regressor = arrays is not None
        if arrays is None:  # 6 joints, or an inexact fit: MuJoCo calls per env, passed in
            arrays = (np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.bool_), np.zeros((1, 1, 1)),
                      np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
        self.ab, self.is_cos, self.A, self.mono_j, self.mono_k = arrays
        self.fresh = np.ones(batch, dtype=bool)
        self.state = np.zeros((batch, n, len(STATE_SLOTS)))
        self.state[:, :, K_S] = self.k_s0
        self.V = np.zeros((batch, n, 9, 81) if self.use_fls else (batch, n, 1, 1))
        self.out = np.zeros((batch, len(SIGNAL_SLOTS), n))
        if self.use_regressor:  # unused placeholders with the right number of dimensions
            self._M, self._bias = np.zeros((1, 1, 1)), np.zeros((1, 1))
        else:
            self._M, self._bias = np.zeros((batch, n, n)), np.zeros((batch, n))
        views = {name: self.out[:, k, :] for k, name in enumerate(SIGNAL_SLOTS)}
        views.update({name: self.state[:, :, k] for k, name in enumerate(STATE_SLOTS)})
        views["u_switching"] = self.out[:, US, :]
        self.signals = {name: views[name] for name in c.SIGNALS}

    def reset(self, mask: np.ndarray) -> None:
        """Restart the envs in ``mask``: ``Ŵ = 0``, ``u_f = 0``, ``ξ = ϱ_s = w_eq = 0``, ``k_s = k_s(0)``."""
        self.fresh[mask] = True
        self.state[mask] = 0.0
        self.state[mask, :, K_S] = self.k_s0
        self.V[mask] = 0.0

    def step(self, obs: np.ndarray) -> np.ndarray:
        """Torques ``(batch, n)`` (a view into :attr:`out`) for observations ``(batch, 5 n)``."""
        obs = np.ascontiguousarray(obs)
        if not self.use_regressor:
            n = self.n
            self.nominal.dynamics(obs[:, :n], obs[:, n : 2 * n], self._M, self._bias)
        family_step(obs, self.use_regressor, self.ab, self.is_cos, self.A, self.mono_j, self.mono_k,
                    self._M, self._bias, self.use_fls, self.use_do, self.switching, self.joint_params, self.consts,
                    self.K_o, self.anti_windup, self.limits, self.z_offset, self.z_gain,
                    self.fresh, self.state, self.V, self.out)
        return self.out[:, U, :]
