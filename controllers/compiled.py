"""Compiled step of the fuzzy ISMC family: FISMC, FISMC-DO and AFISMC-DO (numba).

Why.  The numpy composition of the family (:meth:`controllers.ismc.ISMC._compute` with
the pieces of :mod:`~controllers.fuzzy`, :mod:`~controllers.filters`,
:mod:`~controllers.observer` and :mod:`~controllers.super_twisting`) spends a single-env
call of AFISMC-DO (85 µs) almost entirely on the overhead of ~80 small numpy
operations, and a 64-env call (450 µs) on passes over temporaries of the 729-rule FLS.
Here the same step is one compiled loop over the envs and joints: about 7.5 µs for one
env and 181 µs for 64 (``puma560 perf``; of the 2.8 µs per env, the regressor takes
about 1.1, the 81 exponentials of the memberships 0.5 and the 2,187 weights 0.85).

What.  :func:`family_step` is the step of :meth:`ISMC._compute` for the three FLS
controllers, written out per env and joint.  The numpy composition stays the readable
reference, one paper piece at a time; ``tests/controllers/test_compiled.py`` checks this
kernel against it at 1e-12 over faulted closed-loop runs, for every controller, batch
and joint count.  The algebra is the same; only rounding differs (the FLS output is
summed as ``Σ_k ψ_pair[k] Σ_c m2[c] V[c, k]``, the regressor's features are formed by
angle addition, ``exp`` and ``sin`` are libm's).  The FLS weights are updated literally
by (60) every step, ``Ŵ ← d Ŵ + c ψ`` (the numpy class keeps factored pending terms
instead, to save passes over memory; here the weights of one joint stay in L1).

State layout.  Per env and joint, the scalars of the law are the slots of
``state[b, i, :]`` (``S0`` ... ``WEQ`` below); the FLS weights are ``V[b, i, c, 9a + b']``
for rule ``(a, b', c)``, as in :class:`~controllers.fuzzy.FuzzyApproximator`.  The signals
of a step go to ``out[b, slot, i]`` (``U`` ... ``UF`` below).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .fuzzy import CENTRES, WIDTH_SQUARED, euler_coefficients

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

_NEG_INV_WIDTH = -1.0 / WIDTH_SQUARED  # exp(−(x − c)² / 4)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _sign(x):
    return (x > 0.0) - (x < 0.0)


@_jit
def _memberships(x, out):
    """``μ_a(x) / Σ μ`` of the 9 Gaussians, largest exponent subtracted (fuzzy.normalised_memberships)."""
    dmin = math.inf
    for a in range(9):
        d = (CENTRES[a] - x) ** 2
        out[a] = d
        dmin = min(dmin, d)
    total = 0.0
    for a in range(9):
        w = math.exp((out[a] - dmin) * _NEG_INV_WIDTH)
        out[a] = w
        total += w
    for a in range(9):
        out[a] /= total


@_jit
def _fls_output(V, m0, m1, m2, pair, t):
    """``Ŵᵀψ`` (11) with the weights before the step; fills ``pair[9a + b] = m0[a] m1[b]``.

    ``V`` ``(9, 81)`` is one joint's weights, ``ψ[81a + 9b + c] = m0[a] m1[b] m2[c]``.
    """
    for a in range(9):
        for b in range(9):
            pair[9 * a + b] = m0[a] * m1[b]
    t[:] = 0.0
    for c in range(9):
        mc = m2[c]
        row = V[c]
        for k in range(81):
            t[k] += mc * row[k]
    y = 0.0  # Σ_k pair[k] t[k] = Σ_a m0[a] Σ_b m1[b] t[9a + b]
    for a in range(9):
        inner = 0.0
        for b in range(9):
            inner += m1[b] * t[9 * a + b]
        y += m0[a] * inner
    return y


@_jit
def _fls_update(V, m2, pair, decay, coef):
    """(60) by Euler, ``V ← d V + c ψ`` (``ψ`` from ``pair`` and ``m2`` of :func:`_fls_output`)."""
    for c in range(9):
        xc = coef * m2[c]
        row = V[c]
        for k in range(81):
            row[k] = decay * row[k] + xc * pair[k]


@_jit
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


@_jit
def _regressor(q, qd, ab, is_cos, A, mono_j, mono_k, xx, coef, Y, M, bias):
    """``M(q)`` and ``C q̇ + G`` from the exact regressor of :class:`~controllers.nominal.NominalModel`.

    Features ``cos/sin(a q2 + b q3)`` by angle addition from ``e^{i q2}``, ``e^{i q3}``;
    ``A`` ``(F, 7, n² + n)`` holds the regressor's nonzero rows (monomials ``1, q̇_j q̇_k``).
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


@_jit
def family_step(obs, use_regressor, ab, is_cos, A, mono_j, mono_k, M_in, bias_in,
                use_do, switching, joint_params, consts, K_o, anti_windup, limits, z_offset, z_gain,
                fresh, state, V, out):
    """One control period of FISMC / FISMC-DO / AFISMC-DO for every env of ``obs``.

    The law is that of :meth:`controllers.ismc.ISMC._compute` with the hooks of
    :class:`~controllers.fismc.FISMC` (FLS (24), (60); Butterworth (25)),
    :class:`~controllers.fismc_do.FISMCDO` (DO (34), ``use_do``) and
    :class:`~controllers.afismc_do.AFISMCDO` (super-twisting (48)–(49), ``switching``),
    in that order.  ``M(q)``, ``C q̇ + G`` come from the regressor when
    ``use_regressor``, else from ``M_in``, ``bias_in`` ``(batch, n, n)``, ``(batch, n)``.
    ``anti_windup``: the schemes of :mod:`controllers.ismc` and :mod:`controllers.fismc`
    with the actuator ``limits`` ``(n,)``; the FLS inputs are ``(Z − z_offset) z_gain``
    (:func:`controllers.fuzzy.input_scaling`).
    Updates ``fresh``, ``state``, ``V`` in place and writes the torques and signals to ``out``.
    """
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
    for env in range(B):
        q = obs[env, :n]
        qd = obs[env, n : 2 * n]
        q_d = obs[env, 2 * n : 3 * n]
        qd_d = obs[env, 3 * n : 4 * n]
        qdd_d = obs[env, 4 * n :]
        st = state[env]
        o = out[env]
        if use_regressor:
            _regressor(q, qd, ab, is_cos, A, mono_j, mono_k, xx, coef, Y, M, bias)
        else:
            M[:, :] = M_in[env]
            bias[:] = bias_in[env]
        for i in range(n):
            e[i] = q[i] - q_d[i]  # e1 (52)
            ed[i] = qd[i] - qd_d[i]
            s[i] = ed[i] + joint_params[i, J_LAM] * e[i]  # (16)
        if fresh[env]:
            for i in range(n):
                st[i, S0] = s[i]
                if use_do:  # p(0) = −K_o s(0), so Δ̂(0) = 0 (34)
                    acc = 0.0
                    for j in range(n):
                        acc += K_o[i, j] * s[j]
                    st[i, P_DO] = -acc
            fresh[env] = False
        for i in range(n):
            jp = joint_params[i]
            mu = mus[i]
            # FLS (24): Z_i = [q_i, q̇_i, u_f_i] (scaled), u_f of u[0..k−1] (25)
            _memberships((q[i] - z_offset[i, 0]) * z_gain[i, 0], mu[0])
            _memberships((qd[i] - z_offset[i, 1]) * z_gain[i, 1], mu[1])
            uf = st[i, UF_NEXT]
            o[UF, i] = uf
            _memberships((uf - z_offset[i, 2]) * z_gain[i, 2], mu[2])
            e2[i] = ed[i] + jp[J_K1] * e[i]  # e2 = q̇ − α1, α1 = −K1 e1 + q̇_d (52), (54)
            o[FLS, i] = _fls_output(V[env, i], mu[0], mu[1], mu[2], pairs[i], t)
            dhat = 0.0
            if use_do:  # Δ̂ = p + K_o s (34)
                acc = 0.0
                for j in range(n):
                    acc += K_o[i, j] * s[j]
                dhat = st[i, P_DO] + acc
            o[DHAT, i] = dhat
            a_nom[i] = -jp[J_K1] * ed[i] + qdd_d[i] - e[i] - jp[J_K2] * e2[i]  # α̇1 − e1 − K2 e2
            a0[i] = a_nom[i] - o[FLS, i] - dhat  # Λu0 + f, (59)
            sigma = s[i] - st[i, S0] - st[i, INTEGRAL]  # (27) / (42)
            o[SIGMA, i] = sigma
            o[S, i] = s[i]
            if switching == SWITCH_SUPER_TWISTING:  # v = μ1 |σ|^{1/2} sign σ + ξ (48)
                v[i] = jp[J_MU1] * math.sqrt(abs(sigma)) * _sign(sigma) + st[i, XI]
            else:  # (30) / (45)
                v[i] = jp[J_SWITCH_GAIN] * _sign(sigma)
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
            _fls_update(V[env, i], mus[i, 2], pairs[i], jp[J_FLS_DECAY], fls_coef)  # (60) with e2_i
            # Butterworth (25), direct form II transposed (filters.ButterworthLowPass)
            y = b0 * u + st[i, Z1]
            st[i, Z1] = b1 * u - a1 * y + st[i, Z2]
            st[i, Z2] = b2 * u - a2 * y
            st[i, UF_NEXT] = y
        if use_do:  # p ← p − dt K_o (Γ̂ + Δ̂) (34)
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += K_o[i, j] * a_total[j]
                st[i, P_DO] -= dt * acc
        if switching == SWITCH_SUPER_TWISTING:  # (48)–(49), super_twisting.AdaptiveSuperTwisting.update
            for i in range(n):
                k_s = st[i, K_S]
                drive = k_s * _sign(o[SIGMA, i])
                st[i, XI] += dt * drive
                w = st[i, WEQ] + consts[C_ALPHA_WEQ] * (drive - st[i, WEQ])
                st[i, WEQ] = w
                delta = k_s - (abs(w) / consts[C_V1] + consts[C_V0])
                st[i, DELTA_S] = delta
                st[i, K_S] = max(k_s - dt * (consts[C_RHO0] + st[i, RHO_S]) * _sign(delta), 0.0)
                st[i, RHO_S] += dt * consts[C_BETA_S] * abs(delta)


class FamilyKernel:
    """State, packed parameters and signals of :func:`family_step` for one controller.

    Built by :class:`~controllers.fismc.FISMC` (and subclasses) when their state is
    allocated; ``controller`` supplies ``params``, ``dt``, ``n``, ``nominal``, ``USE_DO``
    and whether the switching term is the super-twisting law (``SUPER_TWISTING``).
    """

    def __init__(self, controller, batch: int):
        from .filters import FirstOrderLowPass, butterworth2_coefficients

        c, p, n = controller, controller.params, controller.n
        self.n, self.batch = n, batch
        self.nominal = c.nominal
        self.use_do = bool(c.USE_DO)
        self.switching = SWITCH_SUPER_TWISTING if c.SUPER_TWISTING else SWITCH_SIGN
        jp = np.zeros((n, 7))
        jp[:, J_LAM], jp[:, J_K1], jp[:, J_K2] = p["lam"], p["K1"], p["K2"]
        jp[:, J_FLS_DECAY], jp[:, J_FLS_GAIN] = euler_coefficients(p["Gamma"], p["gamma"], c.dt)  # (60)
        jp[:, J_SWITCH_GAIN] = c._switch_gain() if self.switching == SWITCH_SIGN else 0.0
        jp[:, J_MU1] = p["mu1"] if self.switching == SWITCH_SUPER_TWISTING else 0.0
        self.joint_params = jp
        bw, aw = butterworth2_coefficients(p["u_filter_cutoff_hz"], c.dt)
        consts = np.zeros(11)
        consts[[C_B0, C_B1, C_B2, C_A1, C_A2]] = bw[0], bw[1], bw[2], aw[1], aw[2]
        consts[C_DT] = c.dt
        self.k_s0 = 0.0
        if self.switching == SWITCH_SUPER_TWISTING:
            consts[[C_V0, C_V1, C_RHO0, C_BETA_S]] = p["v0"], p["v1"], p["rho0"], p["beta_s"]
            consts[C_ALPHA_WEQ] = FirstOrderLowPass(p["weq_time_constant_s"], c.dt, (1,)).alpha
            self.k_s0 = p["k_s0"]
        self.consts = consts
        self.K_o = np.array(p["K_o"], dtype=np.float64) if self.use_do else np.zeros((n, n))
        self.anti_windup = c._limits is not None  # anti_windup on and the limits known
        self.limits = np.array(c._limits, dtype=np.float64) if self.anti_windup else np.full(n, np.inf)
        from .fuzzy import input_scaling

        self.z_offset, self.z_gain = input_scaling(p["fls_input_scaling"], n)
        self._regressor_arrays()
        self.fresh = np.ones(batch, dtype=bool)
        self.state = np.zeros((batch, n, len(STATE_SLOTS)))
        self.state[:, :, K_S] = self.k_s0
        self.V = np.zeros((batch, n, 9, 81))
        self.out = np.zeros((batch, len(SIGNAL_SLOTS), n))
        if self.use_regressor:  # unused placeholders with the right number of dimensions
            self._M, self._bias = np.zeros((1, 1, 1)), np.zeros((1, 1))
        else:
            self._M, self._bias = np.zeros((batch, n, n)), np.zeros((batch, n))
        views = {name: self.out[:, k, :] for k, name in enumerate(SIGNAL_SLOTS)}
        views.update({name: self.state[:, :, k] for k, name in enumerate(STATE_SLOTS)})
        views["u_switching"] = self.out[:, US, :]
        self.signals = {name: views[name] for name in c.SIGNALS}

    def _regressor_arrays(self) -> None:
        """The regressor of the nominal model as ``family_step`` reads it (3 joints only)."""
        nom = self.nominal
        self.use_regressor = nom.regressor is not None
        if not self.use_regressor:  # 6 joints, or an inexact fit: MuJoCo calls per env
            self.ab = np.zeros((1, 2), dtype=np.int64)
            self.is_cos = np.zeros(1, dtype=np.bool_)
            self.A = np.zeros((1, 1, 1))
            self.mono_j = self.mono_k = np.zeros(1, dtype=np.int64)
            return
        freq, phase = nom._freq, nom._phase  # (3, F), (F,): features sin(a q2 + b q3 + phase)
        assert np.all(freq[0] == 0.0)  # joint 1's axis is vertical: nothing depends on q1
        self.ab = np.ascontiguousarray(freq[1:].T.astype(np.int64))
        self.is_cos = phase != 0.0  # phase π/2: cos
        n, nx = self.n, self.n + 1
        pairs = nom._monomials  # q̇_j q̇_k (j <= k), after the constant 1
        mono = [0] + [(j + 1) * nx + (k + 1) for j, k in pairs]  # entries of x ⊗ x, x = [1, q̇]
        self.mono_j = np.array([0] + [j for j, _ in pairs], dtype=np.int64)
        self.mono_k = np.array([0] + [k for _, k in pairs], dtype=np.int64)
        A = nom.regressor.reshape(len(phase), nx * nx, n * n + n)
        self.A = np.ascontiguousarray(A[:, mono, :])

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
                    self._M, self._bias, self.use_do, self.switching, self.joint_params, self.consts,
                    self.K_o, self.anti_windup, self.limits, self.z_offset, self.z_gain,
                    self.fresh, self.state, self.V, self.out)
        return self.out[:, U, :]

