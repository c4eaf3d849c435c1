"""The gain-fault mechanism at the level of the loop (issue 13, item 5).

AFISMC-DO (Table I gains) loses stability when actuator 2 keeps ``g = 0.15`` of its
effectiveness.  A slow first-order observer pole ``g·K_o`` cannot diverge by itself; this
module builds the loop that does and checks it against the simulation.

1. The fault scales every term of u
-----------------------------------
Under ``τ_c = G u`` (``G = diag(1, g, 1)``, (6)), the plant (8) receives ``G`` times the
*whole* command of (44)/(59): the nominal part, ``−Λ⁻¹Ŵᵀψ``, ``−Λ⁻¹Δ̂`` and ``u_s`` alike.

2. Δ̂ is a PI action (34) + (42) + (59)
--------------------------------------
Write ``a_n = α̇1 − e1 − K2 e2 = q̈_d − k1 ė − k0 e`` (``k1 = K1 + K2``, ``k0 = 1 + K1K2``,
(52)–(59)) and ``v = −Λ u_s = μ1|σ|^{1/2} sign σ + ξ`` (48).  By (59)
``Λu0 + f + Ŵᵀψ + Δ̂ = a_n``, so

* the integrand of (42) is ``Λu0 + Π = a_n + λė − ẍ_d =: w`` (f, Ŵᵀψ and Δ̂ cancel), and
  ``σ = s − s(0) − ∫w``;
* the input of (34) is ``Γ̂ + Δ̂ = Λ(u0 + u_s) + f + Ŵᵀψ + λė − ẍ_d + Δ̂ = w − v``, so
  ``p = −K_o s(0) − K_o ∫(w − v)`` with ``p(0) = −K_o s(0)``.

Hence ``Δ̂ = p + K_o s = K_o (s − s(0) − ∫w) + K_o ∫v``, i.e.::

    Δ̂ = K_o (σ + ∫₀ᵗ v dt)                                                   (PI)

exactly, and in the controller's explicit-Euler discretisation also exactly,
``Δ̂[k] = K_o (σ[k] + dt Σ_{j<k} v[j])`` (:func:`pi_identity_check` verifies it on a closed
loop run with ``v[j] = μ1|σ[j]|^{1/2} sign σ[j] + ξ[j]``, ``ξ[j]`` the super-twisting
state before the update of step ``j``).  Moreover σ is a filter of the measured error
only: ``σ̇ = ṡ − w = ë + k1 ė + k0 e``, so ``σ = ė + k1 e + k0 ∫e + const`` (λ of (16)
cancels between s and the λė of (41): it has no influence on the loop).  Without the
STA (v = 0) the DO is a PID on e and the acceleration command is
``a = q̈_d − (k1 + K_o)ė − (k0 + K_o k1)e − K_o k0 ∫e``; with it the STA enters twice,
``a = … − v − K_o ∫v``.

3. The linearised loop (no STA, no FLS)
---------------------------------------
With the exact model (``u = M a + b``, ``b = C q̇ + G_r``) the plant gives
``q̈ = M⁻¹G M a + M⁻¹((G − I) b + F)`` (F: friction (68) and load (69)).  Dropping the
plant terms, the faulted joint (the eigenvector of ``M⁻¹GM`` with eigenvalue g; Table I's
gains are equal on every joint, so this mode decouples) has the characteristic polynomial::

    s³ + g(k1 + K_o) s² + g(k0 + K_o k1) s + g K_o k0 = 0                    (L)

At ``g = 1`` it factors as ``(s² + k1 s + k0)(s + K_o)``: the designed backstepping poles of
(59) and the DO pole of (36).  For ``g < 1`` the DO pole ``g K_o`` and the backstepping pair
interact; Routh–Hurwitz gives stability iff ``g(k1 + K_o)(k0 + K_o k1) > K_o k0``.  At
Table I (k1 = 6, k0 = 10, K_o = 5) and ``g = 0.15`` the roots are ``−1.34`` and
``−0.154 ± 2.36j`` (0.375 Hz, damping ratio 0.065): stable, but nearly undamped.

:func:`linear_model` keeps the plant: the state ``x = [e, ė, σ]`` (3n), linearised about
``e = 0`` on the reference at a frozen time t with ``σ*`` the value that holds
``q̈ = q̈_d``::

    δq̈ = M⁻¹(G M δa + ∂h/∂q δq + ∂h/∂q̇ δq̇),  h = G(M a* + b) − b + F − M q̈_d,
    δa = −k1 δė − k0 δe − K_o δσ,   δσ̇ = δë + k1 δė + k0 δe,

with ``∂h`` by central differences of :class:`controllers.nominal.NominalModel` and the
env's friction/load (``(G − I)∂b/∂q`` is the residual gravity stiffness the fault leaves).
:func:`floquet_exponent` integrates ``δẋ = A(t)δx`` over one period of the reference (70)
from the onset: the largest exponent ``ln|ρ(Φ)|/T`` is the linear loop's verdict.

4. The STA in the loop (describing function)
--------------------------------------------
(PI) puts the STA's ``v`` into the acceleration command as ``v + K_o∫v`` and the
integrator ξ of (48) adds another: ``ξ`` is integrated twice.  :func:`describing_function_poles`
replaces ``μ1|σ|^{1/2} sign σ`` by its first-harmonic gain ``1.1128 μ1/√A`` and
``k_s sign σ`` by ``4 k_s/(πA)`` for a σ oscillation of amplitude A (state
``[e, ė, σ, ξ, ∫v]``).  The STA's twice-integrated part adds phase lag to the lightly damped
pair of (L); a larger μ1 adds proportional action on σ and removes it, and ``K_o/g``
restores the damping of (L) itself.

5. Design rule
--------------
In (L) the DO gain enters every coefficient as the product ``g K_o``; choosing
``K_o = K_o,design / g_min`` (:func:`design_rule_k_o`) gives at ``g_min`` the polynomial
``p_design(s) − (1 − g_min)(k1 s² + k0 s)`` (the DO pole back at ``K_o,design``, the pair
damped again), and ``λmin(K_o) = λmin(K_o,design)/g_min > 1/2`` stays within (40).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["loop_polynomial", "loop_poles", "linear_model", "floquet_exponent", "frozen_time_poles",
           "describing_function_poles", "pi_identity_check", "torque_budget", "measure_oscillation", "design_rule_k_o",
           "run_loop_mechanism", "render_loop_mechanism", "min_duration_s", "MU1_COUNTER_FACTOR", "SIGMA_SIGNALS"]

#: The larger μ1 of the counter-test, as a multiple of the parameter set's μ1.
MU1_COUNTER_FACTOR = 3.0
#: Signals kept in the traces of the mechanism runs.
SIGMA_SIGNALS = ("sigma", "k_s", "disturbance_estimate")
#: Moving-mean window of :func:`measure_oscillation`, s (removes the sliding-mode chattering).
SMOOTHING_S = 0.05
#: Detrended joint-2 error amplitude below which a run has no oscillation to measure, rad.
OSCILLATION_FLOOR_RAD = 1e-3
#: First-harmonic gain of |x|^{1/2} sign x for x = A sin θ, times √A:
#: (2/π) ∫₀^π sin^{3/2}θ dθ = (2/π) √π Γ(5/4)/Γ(7/4) ≈ 1.1128.
_DF_SQRT = (2.0 / math.pi) * math.sqrt(math.pi) * math.gamma(1.25) / math.gamma(1.75)


def _diag(x: Any, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        return np.diag(x).copy()
    return np.broadcast_to(x, (n,)).astype(np.float64)


def _scalar_gains(params: dict[str, Any], joint: int = 2) -> tuple[float, float, float]:
    """``(k1, k0, K_o)`` of joint ``joint`` (1-based): ``k1 = K1 + K2``, ``k0 = 1 + K1 K2``."""
    i = joint - 1
    n = max(i + 1, np.atleast_1d(params["K1"]).shape[-1])
    K1, K2 = _diag(params["K1"], n)[i], _diag(params["K2"], n)[i]
    K_o = _diag(params["K_o"], n)[i]
    return float(K1 + K2), float(1.0 + K1 * K2), float(K_o)


def loop_polynomial(g: float, k1: float, k0: float, K_o: float) -> np.ndarray:
    """Coefficients (highest first) of (L): ``s³ + g(k1+K_o)s² + g(k0+K_o k1)s + g K_o k0``."""
    return np.array([1.0, g * (k1 + K_o), g * (k0 + K_o * k1), g * K_o * k0])


def loop_poles(g: float, params: dict[str, Any], joint: int = 2) -> np.ndarray:
    """Roots of (L) for the gains of ``params`` on ``joint``, sorted by real part (descending)."""
    k1, k0, K_o = _scalar_gains(params, joint)
    r = np.roots(loop_polynomial(g, k1, k0, K_o))
    return r[np.argsort(-r.real)]


def _effect_env(env_kwargs: dict[str, Any] | None):
    import gymnasium as gym

    from puma560 import envs  # noqa: F401

    return gym.make("Puma560-v0", **(env_kwargs or {})).unwrapped


def _external(env, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    n = env.active_joints
    out = [0.0] * n
    ql, qdl = q.tolist(), qd.tolist()
    if env.friction is not None:
        env.friction.torque(t, ql, qdl, out)
    for d in env.disturbances:
        d.torque(t, ql, qdl, out)
    return np.asarray(out)


class _LoopModel:
    """Plant + reference of the linearisation (one NominalModel, one env for friction/load)."""

    def __init__(self, env_kwargs: dict[str, Any] | None = None):
        from puma560.controllers.nominal import NominalModel

        self.env = _effect_env({k: v for k, v in (env_kwargs or {}).items() if k != "faults"})
        self.n = self.env.active_joints
        self.nominal = NominalModel(self.n)

    def close(self) -> None:
        self.env.close()

    def Mb(self, q, qd):
        M, b = self.nominal.dynamics_reference(q[None], qd[None])
        return M[0], b[0]

    def A(self, t: float, g: float, params: dict[str, Any], joint: int = 2, eps: float = 1e-6) -> np.ndarray:
        n = self.n
        q0, v0, a_d = (np.asarray(x, dtype=np.float64) for x in self.env.reference(t))
        K1, K2 = _diag(params["K1"], n), _diag(params["K2"], n)
        K_o = np.asarray(params["K_o"], dtype=np.float64)
        K_o = np.diag(K_o) if K_o.ndim < 2 else K_o
        K_o = np.broadcast_to(K_o, (n, n)) if K_o.shape != (n, n) else K_o
        k1, k0 = K1 + K2, 1.0 + K1 * K2
        G = np.eye(n)
        G[joint - 1, joint - 1] = g
        M, b = self.Mb(q0, v0)
        F = _external(self.env, t, q0, v0)
        u_star = np.linalg.solve(G, M @ a_d + b - F)  # the torque that keeps q̈ = q̈_d
        a_star = np.linalg.solve(M, u_star - b)

        def h(q, v):
            Mq, bq = self.Mb(q, v)
            return G @ (Mq @ a_star + bq) - bq + _external(self.env, t, q, v) - Mq @ a_d

        Hq, Hv = np.empty((n, n)), np.empty((n, n))
        for j in range(n):
            d = np.zeros(n)
            d[j] = eps
            Hq[:, j] = (h(q0 + d, v0) - h(q0 - d, v0)) / (2 * eps)
            Hv[:, j] = (h(q0, v0 + d) - h(q0, v0 - d)) / (2 * eps)
        Mi = np.linalg.inv(M)
        B = Mi @ G @ M
        Z, I = np.zeros((n, n)), np.eye(n)
        r2 = np.hstack([Mi @ Hq - B * k0, Mi @ Hv - B * k1, -B @ K_o])
        r3 = r2 + np.hstack([np.diag(k0), np.diag(k1), Z])
        return np.vstack([np.hstack([Z, I, Z]), r2, r3])


def linear_model(g: float, t: float, params: dict[str, Any], *, joint: int = 2,
                 env_kwargs: dict[str, Any] | None = None) -> np.ndarray:
    """``A`` (3n × 3n) of the loop linearised at time ``t`` of the reference (Section 3 above).

    ``env_kwargs`` selects the friction/load of ``Puma560-v0`` (e.g. ``{"friction": None,
    "disturbances": None}`` for the bare model)."""
    m = _LoopModel(env_kwargs)
    try:
        return m.A(t, g, params, joint)
    finally:
        m.close()


def frozen_time_poles(g: float, params: dict[str, Any], *, times, joint: int = 2,
                      env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Eigenvalues of ``A(t)`` at each of ``times``: the range of the largest real part and
    the frequency of the least damped pole where it is largest."""
    m = _LoopModel(env_kwargs)
    try:
        best = []
        for t in times:
            ev = np.linalg.eigvals(m.A(float(t), g, params, joint))
            i = int(np.argmax(ev.real))
            best.append((float(ev[i].real), float(abs(ev[i].imag)) / (2 * math.pi), float(t)))
    finally:
        m.close()
    arr = np.array(best)
    k = int(np.argmax(arr[:, 0]))
    return {"max_real_max": float(arr[:, 0].max()), "max_real_min": float(arr[:, 0].min()),
            "unstable_fraction": float(np.mean(arr[:, 0] > 0)), "frequency_hz_at_max": float(arr[k, 1]),
            "t_at_max": float(arr[k, 2])}


def floquet_exponent(g: float, params: dict[str, Any], *, t0: float, period: float, h: float = 0.05,
                     joint: int = 2, env_kwargs: dict[str, Any] | None = None) -> float:
    """Largest exponent ``ln|ρ(Φ)|/T`` of ``δẋ = A(t)δx`` over ``[t0, t0 + T]`` (RK4, step h)."""
    m = _LoopModel(env_kwargs)
    try:
        N = max(1, int(round(period / h)))
        h = period / N
        Phi = np.eye(3 * m.n)
        A0 = m.A(t0, g, params, joint)
        for k in range(N):
            t = t0 + k * h
            Am, A1 = m.A(t + h / 2, g, params, joint), m.A(t + h, g, params, joint)
            c1 = A0 @ Phi
            c2 = Am @ (Phi + 0.5 * h * c1)
            c3 = Am @ (Phi + 0.5 * h * c2)
            c4 = A1 @ (Phi + h * c3)
            Phi = Phi + (h / 6.0) * (c1 + 2 * c2 + 2 * c3 + c4)
            A0 = A1
    finally:
        m.close()
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    return math.log(rho) / period


def describing_function_poles(g: float, params: dict[str, Any], *, sigma_amplitude: float | None, k_s: float,
                              joint: int = 2) -> np.ndarray:
    """Poles of the faulted mode with the STA in its first-harmonic approximation (Section 4).

    State ``[e, ė, σ, ξ, ∫v]``; ``sigma_amplitude`` None gives (L) (the 3 poles only)."""
    k1, k0, K_o = _scalar_gains(params, joint)
    mu1 = float(_diag(params["mu1"], max(joint, np.atleast_1d(params["mu1"]).shape[-1]))[joint - 1])
    if sigma_amplitude is None:
        return loop_poles(g, params, joint)
    if not sigma_amplitude > 0:
        raise ValueError(f"sigma_amplitude must be positive, got {sigma_amplitude!r}")
    n_mu = _DF_SQRT * mu1 / math.sqrt(sigma_amplitude)
    n_sign = 4.0 / (math.pi * sigma_amplitude)
    r2 = np.array([-g * k0, -g * k1, -g * (K_o + n_mu), -g, -g * K_o])  # ë = g a − q̈_d + q̈_d
    r3 = r2 + np.array([k0, k1, 0.0, 0.0, 0.0])  # σ̇ = ë + k1 ė + k0 e
    A = np.array([[0.0, 1.0, 0.0, 0.0, 0.0], r2, r3, [0.0, 0.0, k_s * n_sign, 0.0, 0.0], [0.0, 0.0, n_mu, 1.0, 0.0]])
    r = np.linalg.eigvals(A)
    return r[np.argsort(-r.real)]


def pi_identity_check(result: Any, params: dict[str, Any], dt: float) -> dict[str, Any]:
    """Check ``Δ̂[k] = K_o(σ[k] + dt Σ_{j<k} v[j])`` (PI) on a recorded AFISMC-DO run.

    ``v[j] = μ1|σ[j]|^{1/2} sign σ[j] + ξ[j]`` with ``ξ[j]`` the signal ``xi`` of step j − 1
    (the signal is read after the update; ``ξ[0] = 0``).  Returns the max abs error and its
    ratio to ``max|Δ̂|``; also the independent ``v = −M⁻¹u_s`` reading's max difference."""
    from puma560.controllers.nominal import NominalModel

    sig = result.signals
    sigma, xi, dhat = (np.asarray(sig[k], dtype=np.float64) for k in ("sigma", "xi", "disturbance_estimate"))
    n = sigma.shape[1]
    mu1 = _diag(params["mu1"], n)
    K_o = np.asarray(params["K_o"], dtype=np.float64)
    xi_before = np.vstack([np.zeros((1, n)), xi[:-1]])
    v = mu1 * np.sqrt(np.abs(sigma)) * np.sign(sigma) + xi_before
    cum = np.vstack([np.zeros((1, n)), np.cumsum(v, axis=0)[:-1]]) * dt
    pred = (sigma + cum) @ K_o.T
    err = float(np.max(np.abs(dhat - pred)))
    scale = float(np.max(np.abs(dhat)))
    nom = NominalModel(n)
    M = nom.mass_matrix(result.q_start)
    v_us = -np.linalg.solve(M, np.asarray(sig["us"], dtype=np.float64)[..., None])[..., 0]
    return {"max_abs_error": err, "max_abs_dhat": scale, "relative_error": err / scale if scale > 0 else None,
            "v_from_us_max_difference": float(np.max(np.abs(v_us - v))), "steps": int(sigma.shape[0])}


def measure_oscillation(t: np.ndarray, x: np.ndarray, *, start: float, end: float) -> dict[str, Any]:
    """Frequency, amplitude and growth rate of ``x`` on ``[start, end)``.

    The signal is detrended by a cubic (the reference-driven part varies at 0.1 Hz) and
    smoothed by a moving mean of :data:`SMOOTHING_S`; frequency from zero crossings
    (``crossings / 2 / duration``) and the two largest local maxima of the (Hann, zero-padded)
    spectrum in 0.2–20 Hz (``fft_peaks``: ``[f, magnitude / largest]``); amplitude ``√2·RMS``; growth rate the slope of ``ln`` of the per-half-cycle
    peaks (1/s)."""
    m = (t >= start) & (t < end)
    if m.sum() < 16:
        return {"start_s": start, "end_s": end, "frequency_hz": None, "fft_peak_hz": None, "fft_peaks": [],
                "amplitude": None, "growth_per_s": None}
    tt, xx = t[m].astype(np.float64), x[m].astype(np.float64)
    xx = xx - np.polyval(np.polyfit(tt - tt[0], xx, 3), tt - tt[0])
    dt = float(np.median(np.diff(tt)))
    w = max(1, int(round(SMOOTHING_S / dt)))
    if xx.size > 2 * w:  # a moving mean of SMOOTHING_S removes the sliding-mode chattering
        xx = np.convolve(xx, np.full(w, 1.0 / w), mode="same")[w:-w]
        tt = tt[w:-w]
    zc = np.flatnonzero(np.diff(np.signbit(xx)))
    span = float(tt[-1] - tt[0])
    freq = len(zc) / 2.0 / span if span > 0 else None
    spec = np.abs(np.fft.rfft(xx * np.hanning(xx.size), n=8 * xx.size))  # zero-padded ×8
    f = np.fft.rfftfreq(8 * xx.size, dt)
    band = np.flatnonzero((f > 0.2) & (f < 20.0))
    local = [i for i in band[1:-1] if spec[i] > spec[i - 1] and spec[i] >= spec[i + 1]]
    local.sort(key=lambda i: -spec[i])
    peaks = [[float(f[i]), float(spec[i] / spec[local[0]])] for i in local[:2]]
    peak = peaks[0][0] if peaks else None
    growth = None
    if len(zc) >= 4:
        pk_t, pk = [], []
        for a, b in zip(zc[:-1], zc[1:]):
            j = a + int(np.argmax(np.abs(xx[a:b + 1])))
            pk_t.append(tt[j])
            pk.append(abs(xx[j]))
        pk = np.maximum(np.asarray(pk), 1e-300)
        growth = float(np.polyfit(np.asarray(pk_t), np.log(pk), 1)[0])
    return {"start_s": start, "end_s": end, "frequency_hz": freq, "fft_peak_hz": peak, "fft_peaks": peaks,
            "amplitude": float(math.sqrt(2.0) * np.sqrt(np.mean(xx**2))), "growth_per_s": growth}


def design_rule_k_o(g_min: float, params: dict[str, Any]) -> np.ndarray:
    """The observer gain the rule gives for a worst remaining effectiveness ``g_min``.

    ``K_o = K_o,design / g_min`` (module docstring, Section 5): it keeps the product
    ``g K_o`` of (L) at its design value down to ``g_min`` and satisfies (40)
    (``λmin = λmin(K_o,design)/g_min > 1/2`` for ``0 < g_min <= 1``).  Returns the (n, n)
    matrix; ``params`` needs ``K_o`` (a validated controller's ``params``)."""
    if isinstance(g_min, bool) or not isinstance(g_min, (int, float, np.integer, np.floating)) \
            or not (0.0 < float(g_min) <= 1.0):
        raise ValueError(f"g_min must be a number in (0, 1] (the worst remaining effectiveness), got {g_min!r}")
    K_o = np.atleast_1d(np.asarray(params["K_o"], dtype=np.float64))
    K_o = np.diag(K_o) if K_o.ndim == 1 else K_o
    from puma560.controllers.observer import check_observer_gain

    check_observer_gain(K_o)
    rule = K_o / float(g_min)
    check_observer_gain(rule)  # (40)
    return rule


def torque_budget(g: float, *, t_from: float, t_to: float, joint: int = 2, step: float = 0.01) -> dict[str, Any]:
    """What the reference (70) asks of actuator ``joint`` on ``[t_from, t_to]`` against what it can give.

    ``τ_needed = M q̈_d + C q̇_d + G − F`` along the reference (exact inverse dynamics with the
    friction (68) and load (69) of ``Puma560-v0``): the applied torque that tracks exactly.
    With a remaining effectiveness g the command must be ``τ_needed / g``; each actuator
    mode delivers at most ``g · limit``."""
    from puma560.envs.puma560_env import GENEROUS_TORQUE_LIMITS, PUMA_TORQUE_LIMITS

    m = _LoopModel()
    try:
        peak = 0.0
        for t in np.arange(t_from, t_to, step):
            q, qd, qdd = (np.asarray(x, dtype=np.float64) for x in m.env.reference(float(t)))
            M, b = m.Mb(q, qd)
            peak = max(peak, float(abs((M @ qdd + b - _external(m.env, float(t), q, qd))[joint - 1])))
    finally:
        m.close()
    limits = {"generous": float(GENEROUS_TORQUE_LIMITS[joint - 1]), "puma": float(PUMA_TORQUE_LIMITS[joint - 1])}
    return {"joint": joint, "g": g, "t_from_s": t_from, "t_to_s": t_to, "needed_peak_nm": peak,
            "command_needed_nm": peak / g, "limits_nm": limits,
            "deliverable_nm": {k: g * v for k, v in limits.items()},
            "feasible": {k: g * v >= peak for k, v in limits.items()}}


def _params(params: str) -> dict[str, Any]:
    from puma560 import controllers

    c = controllers.make_controller("afismc_do", None, params=params, active_joints=3, control_dt=1e-3)
    return dict(c.params)


def _tolist(p: dict[str, Any]) -> dict[str, Any]:
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in p.items()}


def _identity_run(params: str, *, seed: int, duration: float = 3.0, g: float = 0.15, onset: float = 0.5) -> dict[str, Any]:
    """A short full-precision closed loop (gain fault on actuator 2 at ``onset``) for (PI)."""
    from puma560 import controllers

    from ..evaluate import evaluate, make_env

    env = make_env("Puma560-v0", {"faults": [{"type": "gain", "joint": 2, "value": g, "onset": onset}]},
                   duration=duration)
    try:
        pol = controllers.make_controller("afismc_do", env, params=params)
        res = evaluate(pol, env, seed=seed, record=True)
        dt = float(env.unwrapped.control_dt)
        u = np.asarray(res.signals["u0"]) + np.asarray(res.signals["us"])
        clipped = int(np.sum(np.abs(u) > np.asarray(env.action_space.high)))
    finally:
        env.close()
    out = pi_identity_check(res, pol.params, dt)
    out.update({"duration_s": duration, "g": g, "onset_s": onset, "clipped_samples": clipped})
    return out


def _reference_period() -> float:
    from puma560.envs.reference import READINGS

    return 2.0 * math.pi / READINGS["pi_t_over_5"]


def min_duration_s() -> float:
    """Shortest run for :func:`run_loop_mechanism`: one reference period after the onset at 75 %."""
    return 4.0 * _reference_period()


def run_loop_mechanism(*, duration: float, seed: int, workers: int = 1, progress: bool = False,
                       params: str = "paper", effectiveness=None, evidence: bool = True,
                       counter_tests: bool = True) -> dict[str, Any]:
    """Evidence for the loop mechanism (module docstring); a JSON-able dict.

    Runs (through :func:`benchmarks.paper.jobs.run_job`): AFISMC-DO with ``params`` under a gain
    fault on actuator 2 from ``0.75 duration`` for each ``g`` of ``effectiveness`` (default
    :data:`benchmarks.paper.SWEEP_EFFECTIVENESS`), the counter-tests at the smallest g
    (``K_o/g`` and ``μ1 × MU1_COUNTER_FACTOR``; with ``counter_tests``), and, with ``evidence``, the evidence rows:
    ``Puma560Fault-v0`` ((71), g_min = 0.15) with the set and with the set plus
    :func:`design_rule_k_o`, in both actuator modes.  Each sweep run gets the linear
    loop's poles (L), the Floquet exponent and frozen-time range of :func:`linear_model`,
    the oscillation of joint 2's e and σ measured from 1 s after the onset to 0.5 s before
    the divergence (or the end), and the describing-function poles at the measured σ
    amplitude and mean ``k_s``.
    """
    from .jobs import SCENARIOS, SWEEP_EFFECTIVENESS, _run_jobs

    effectiveness = tuple(SWEEP_EFFECTIVENESS if effectiveness is None else effectiveness)
    p = _params(params)
    onset = round(0.75 * duration, 6)
    g_min = float(min(effectiveness))
    period = _reference_period()
    base = {"env_id": SCENARIOS["normal"], "policy": "afismc_do", "params": params, "seed": seed,
            "duration": duration, "trace": True, "trace_signals": SIGMA_SIGNALS, "fault_onsets": [onset]}
    cases: list[tuple[str, float, dict[str, Any]]] = []
    jobs = []
    for g in effectiveness:
        cases.append(("sweep", float(g), {}))
    if counter_tests and g_min < 1.0:
        cases.append(("K_o / g", g_min, {"K_o": (np.asarray(p["K_o"]) / g_min).tolist()}))
        cases.append((f"mu1 x {MU1_COUNTER_FACTOR:g}", g_min,
                      {"mu1": (np.asarray(p["mu1"]) * MU1_COUNTER_FACTOR).tolist()}))
    for variant, g, over in cases:
        faults = [] if g >= 1.0 else [{"type": "gain", "joint": 2, "value": g, "onset": onset}]
        jobs.append({**base, "scenario": f"gain2_{g:g}" + ("" if variant == "sweep" else f"_{variant}"),
                     "env_kwargs": {"faults": faults}, "overrides": over})
    rule = design_rule_k_o(0.15, p)
    ev_cases = []
    if evidence:
        from .jobs import _paper_data

        onsets = [float(o) for o in _paper_data()["fault_onsets_s"] if o < duration]
        for mode in ("generous", "puma"):
            for label, over in (("Table I", {}), ("Table I + rule", {"K_o": rule.tolist()})):
                ev_cases.append((mode, label))
                jobs.append({"env_id": SCENARIOS["fault"], "policy": "afismc_do", "params": params, "seed": seed,
                             "duration": duration, "trace": False, "scenario": "fault",
                             "env_kwargs": {"action_limits": mode}, "overrides": over, "fault_onsets": onsets})
    out = _run_jobs(jobs, workers=workers, progress=progress)

    rows = []
    for (variant, g, over), res in zip(cases, out[: len(cases)]):
        r, tr = res["row"], res["trace"]
        q = {**p, **{k: np.asarray(v) for k, v in over.items()}}
        t = np.asarray(tr["t"], dtype=np.float64)
        end = (r["diverged_at_s"] - 0.5) if r["diverged"] else float(t[-1])
        start = onset + 1.0 if g < 1.0 else 1.0
        e_osc = measure_oscillation(t, np.asarray(tr["e"])[:, 1], start=start, end=end)
        s_osc = measure_oscillation(t, np.asarray(tr["signals"]["sigma"])[:, 1], start=start, end=end)
        win = (t >= start) & (t < end)
        k_s = float(np.mean(np.asarray(tr["signals"]["k_s"])[win, 1])) if win.any() else float(q["k_s0"])
        poles = loop_poles(g, q)
        df = (describing_function_poles(g, q, sigma_amplitude=s_osc["amplitude"], k_s=k_s)
              if s_osc["amplitude"] else None)
        floq = floquet_exponent(g, q, t0=onset, period=period)
        frozen = frozen_time_poles(g, q, times=onset + np.linspace(0.0, period, 41)[:-1])
        after = r["faults"][0]["rmse_after"][1] if r["faults"] and r["faults"][0]["rmse_after"] else None
        lead = poles[0]
        rows.append({
            "variant": variant, "effectiveness": g, "overrides": over,
            "K_o_min": float(np.linalg.eigvalsh(np.atleast_2d(q["K_o"])).min()),
            "mu1": float(_diag(q["mu1"], 3)[1]),
            "do_pole_per_s": g * float(np.linalg.eigvalsh(np.atleast_2d(q["K_o"])).min()),
            "loop_poles": [[float(z.real), float(z.imag)] for z in poles],
            "loop_max_real": float(lead.real), "loop_frequency_hz": float(abs(lead.imag)) / (2 * math.pi),
            "loop_damping_ratio": float(-lead.real / abs(lead)),
            "floquet_exponent": floq, "frozen": frozen,
            "df_poles": [[float(z.real), float(z.imag)] for z in df] if df is not None else None,
            "df_max_real": float(df[0].real) if df is not None else None,
            "df_frequency_hz": float(abs(df[0].imag)) / (2 * math.pi) if df is not None else None,
            "k_s_mean": k_s,
            "measured_e2": e_osc, "measured_sigma2": s_osc,
            "rmse_after_onset": after, "diverged": bool(r["diverged"]), "diverged_at_s": r["diverged_at_s"],
            "stable": r.get("stable"), "stability_reasons": r.get("stability_reasons"),
        })
    evidence_rows = []
    for (mode, label), res in zip(ev_cases, out[len(cases):]):
        r = res["row"]
        evidence_rows.append({"actuator_limits": mode, "gains": label, "K_o": np.asarray(r["parameters"]["K_o"]).tolist(),
                              "rmse": r["rmse"], "rmse_max": r["rmse_max"], "rmse_mean": r["rmse_mean"],
                              "max_abs_error": r["max_abs_error"], "diverged": bool(r["diverged"]),
                              "diverged_at_s": r["diverged_at_s"], "stable": r.get("stable"),
                              "stability_reasons": r.get("stability_reasons"), "peak_torque": r.get("peak_torque")})
    k1, k0, K_o = _scalar_gains(p)
    return {
        "policy": "afismc_do", "params": params, "joint": 2, "onset_s": onset, "duration_s": duration,
        "seed": seed, "reference_period_s": period,
        "gains": {"k1": k1, "k0": k0, "K_o": K_o, "lam": float(_diag(p["lam"], 3)[1]), "mu1": float(_diag(p["mu1"], 3)[1])},
        "routh_g_critical": K_o * k0 / ((k1 + K_o) * (k0 + K_o * k1)),
        "pi_identity": _identity_run(params, seed=seed),
        "rows": rows,
        "design_rule": {"g_min": 0.15, "formula": "K_o = K_o,design / g_min", "K_o": rule.tolist(),
                        "lambda_min": float(np.linalg.eigvalsh(rule).min()),
                        "loop_poles_at_g_min": [[float(z.real), float(z.imag)]
                                                for z in loop_poles(0.15, {**p, "K_o": rule})]},
        "evidence": evidence_rows,
        "torque_budget": torque_budget(0.15, t_from=min(30.0, duration), t_to=duration),
    }


#: Worst-joint RMSE the issue's acceptance asks of Table I + the rule under (71), rad.
ACCEPTANCE_RMSE_RAD = 0.01


def _c(z) -> str:
    from ..formatting import fmt

    re, im = z
    return fmt(re, 3) if abs(im) < 1e-9 else f"{fmt(re, 3)} ± {fmt(abs(im), 3)}j"


def _peaks(m: dict) -> str:
    from ..formatting import fmt

    return " and ".join(fmt(f, 3) for f, _ in (m.get("fft_peaks") or [])) or "—"


def _agree(rows: list[dict], key: str) -> tuple[int, int]:
    pairs = [(r[key] > 0, r["diverged"]) for r in rows if r.get(key) is not None]
    return sum(a == b for a, b in pairs), len(pairs)


def render_loop_mechanism(mech: dict) -> list[str]:
    """Markdown lines of the loop-mechanism section; every verdict is computed from ``mech``."""
    from ..formatting import fmt

    if not mech or not mech.get("rows"):
        return []
    L: list[str] = []
    gains, pi = mech["gains"], mech["pi_identity"]
    L.append(f"**The gain-fault mechanism at the level of the loop (evidence runs, `mechanism.json` → `loop`).** "
             f"AFISMC-DO ({mech['params']}), loss of effectiveness g of actuator {mech['joint']} from "
             f"{fmt(mech['onset_s'])} s. Under τ_c = g·u the fault scales every term of u (nominal, FLS, −Λ⁻¹Δ̂ and u_s). "
             "By (34), (42) and (59) the observer is a PI action on σ: Δ̂ = K_o(σ + ∫v dt), v = −Λu_s = "
             "μ1|σ|^½ sign σ + ξ (48), and σ = ė + k1 e + k0∫e + const (k1 = K1 + K2, k0 = 1 + K1K2), so without the "
             "STA the DO is a PID on e. "
             f"Check on a {fmt(pi['duration_s'])} s closed loop (g = {fmt(pi['g'])} from {fmt(pi['onset_s'])} s): "
             f"max |Δ̂ − K_o(σ + dt Σv)| = {fmt(pi['max_abs_error'], 3)} rad/s² for max |Δ̂| = {fmt(pi['max_abs_dhat'], 3)} "
             f"(relative {fmt(pi['relative_error'], 3)}; {pi['clipped_samples']} clipped samples).")
    L.append("")
    L.append(f"Without STA and FLS the faulted mode has the loop polynomial (L) s³ + g(k1+K_o)s² + g(k0+K_o k1)s + gK_o k0 "
             f"(k1 = {fmt(gains['k1'])}, k0 = {fmt(gains['k0'])}, K_o = {fmt(gains['K_o'])}): at g = 1 the designed poles "
             "(s² + k1 s + k0)(s + K_o), and by Routh–Hurwitz stable iff g > K_o k0/((k1+K_o)(k0+K_o k1)) = "
             f"{fmt(mech['routh_g_critical'], 3)}. The linearised loop with the plant (gravity, friction (68), load (69), "
             "coupling) is summarised by its Floquet exponent over one reference period from the onset and the range of "
             "its frozen-time largest real part. DF: the STA replaced by its describing function at the σ₂ amplitude "
             "measured in the run. Measured: joint 2 from 1 s after the onset to 0.5 s before the divergence (or the end), "
             "detrended.")
    L.append("")
    L.append("| g | variant | DO pole g·K_o (1/s) | (L): least-damped poles (1/s) | f (Hz) | ζ | Floquet exp. (1/s) | "
             "frozen max Re (1/s) | DF pole at measured σ₂ (1/s) | DF f (Hz) | measured σ₂: spectral peaks (Hz), growth (1/s), amplitude | "
             "measured e₂: spectral peaks (Hz), amplitude (rad) | diverged |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    floor = OSCILLATION_FLOOR_RAD
    for r in mech["rows"]:
        me, ms = r["measured_e2"], r["measured_sigma2"]
        osc = me["amplitude"] is not None and me["amplitude"] > floor
        df = r["df_poles"][0] if r["df_poles"] else None
        L.append(f"| {fmt(r['effectiveness'])} | {r['variant']} | {fmt(r['do_pole_per_s'], 3)} | {_c(r['loop_poles'][0])} | "
                 f"{fmt(r['loop_frequency_hz'], 3)} | {fmt(r['loop_damping_ratio'], 2)} | {fmt(r['floquet_exponent'], 3)} | "
                 f"{fmt(r['frozen']['max_real_min'], 3)} … {fmt(r['frozen']['max_real_max'], 3)} | "
                 + (f"{_c(df)} | {fmt(r['df_frequency_hz'], 3)} | " if osc and df else "— | — | ")
                 + (f"{_peaks(ms)}; {fmt(ms['growth_per_s'], 2)}; {fmt(ms['amplitude'], 3)} | "
                    f"{_peaks(me)}; {fmt(me['amplitude'], 3)} | " if osc else
                    f"no oscillation above {fmt(floor)} rad | — | ")
                 + f"{fmt(r['diverged'])}" + (f" at {fmt(r['diverged_at_s'])} s" if r["diverged"] else "") + " |")
    sweep = [r for r in mech["rows"] if r["variant"] == "sweep"]
    div = [r for r in sweep if r["diverged"]]
    L.append("")
    a_f, n_f = _agree(sweep, "floquet_exponent")
    a_z, n_z = [sum((r["frozen"]["max_real_max"] > 0) == r["diverged"] for r in sweep), len(sweep)]
    osc_rows = [r for r in sweep if r["measured_e2"]["amplitude"] and r["measured_e2"]["amplitude"] > floor]
    a_d = sum(((r["df_max_real"] or 0) > 0) == r["diverged"] for r in osc_rows)
    a_d += sum(not r["diverged"] for r in sweep if r not in osc_rows)
    L.append(f"Prediction against the simulation ({len(div)} of {len(sweep)} sweep runs diverged): the sign of the "
             f"linear loop's Floquet exponent agrees with the divergence flag in {a_f} of {n_f} runs, the sign of its "
             f"frozen-time maximum in {a_z} of {n_z}, and the describing-function loop at the measured amplitude "
             f"(no oscillation counted as stable) in {a_d} of {len(sweep)}.")
    for r in div:
        ms = r["measured_sigma2"]
        lp = r["loop_poles"][0]
        L.append(f"At g = {fmt(r['effectiveness'])} the DO pole g·K_o = {fmt(r['do_pole_per_s'], 3)} 1/s is real and stable; "
                 + (f"what loses stability is the pair of (L) it interacts with, {_c(lp)} 1/s "
                    if lp[0] > 0 else
                    f"the pair of (L) it interacts with is left lightly damped but stable, {_c(lp)} 1/s ")
                 + f"(ζ = {fmt(r['loop_damping_ratio'], 2)}, {fmt(r['loop_frequency_hz'], 3)} Hz). "
                 + ("The linear loop without the STA is still stable there (Floquet exponent "
                    f"{fmt(r['floquet_exponent'], 3)} 1/s), so it does not explain the divergence alone; "
                    if r["floquet_exponent"] < 0 else
                    f"The linear loop is unstable there (Floquet exponent {fmt(r['floquet_exponent'], 3)} 1/s); ")
                 + f"frozen in time the residual plant terms make it unstable on {fmt(100 * r['frozen']['unstable_fraction'], 2)} % "
                 f"of the reference period (largest real part {fmt(r['frozen']['max_real_max'], 3)} 1/s). "
                 + (f"With the STA's describing function at the measured σ₂ amplitude {fmt(ms['amplitude'], 3)} the loop has "
                    f"{_c(r['df_poles'][0])} 1/s ({fmt(r['df_frequency_hz'], 3)} Hz), "
                    + ("growing: the STA, which (PI) feeds in as v + K_o∫v, destabilises the nearly undamped loop. "
                       if r["df_poles"][0][0] > 0 else
                       "not growing: the describing-function model does not explain the divergence either. ")
                    + "Measured before the divergence: σ₂ grows at "
                    f"{fmt(ms['growth_per_s'], 2)} 1/s (DF: {fmt(r['df_poles'][0][0], 2)}) with spectral peaks at {_peaks(ms)} Hz "
                    f"and zero crossings at {fmt(ms['frequency_hz'], 3)} Hz, e₂ peaks at {_peaks(r['measured_e2'])} Hz; "
                    f"predicted: DF {fmt(r['df_frequency_hz'], 3)} Hz, (L) pair {fmt(r['loop_frequency_hz'], 3)} Hz, "
                    f"frozen-time most unstable {fmt(r['frozen']['frequency_hz_at_max'], 3)} Hz." if r["df_poles"] else ""))
    for r in mech["rows"]:
        if r["variant"] == "sweep":
            continue
        same = next((x for x in sweep if x["effectiveness"] == r["effectiveness"]), None)
        if r["diverged"]:
            verdict = f"still diverges (at {fmt(r['diverged_at_s'])} s)"
        else:  # "stable" only by the stability test (benchmarks.metrics.stability)
            st = r.get("stable")
            verdict = "does not diverge" + ("" if st is None else
                                            "; stability test: stable" if st else
                                            "; stability test: not stable (" + ", ".join(r.get("stability_reasons") or []) + ")")
        if r["variant"].startswith("K_o"):
            why = (f"(L) becomes {_c(r['loop_poles'][0])} 1/s (ζ = {fmt(r['loop_damping_ratio'], 2)}): restoring g·K_o restores "
                   "the damping of the whole loop, not only the observer's speed")
        else:
            why = (f"(L) and the linear loop do not contain μ1 (same poles {_c(r['loop_poles'][0])} 1/s, same DO pole "
                   f"{fmt(r['do_pole_per_s'], 3)} 1/s); the describing-function loop "
                   + (f"at the measured amplitude has {_c(r['df_poles'][0])} 1/s" if r["df_poles"] and r["measured_e2"]["amplitude"]
                      and r["measured_e2"]["amplitude"] > floor else "has no oscillation to act on")
                   + ": μ1 adds proportional action on σ (twice, through v and K_o∫v) against the lag of the "
                   "twice-integrated ξ")
        L.append(f"Counter-test {r['variant']} at g = {fmt(r['effectiveness'])}: the loop {verdict}"
                 + (f" (joint-2 RMSE after the onset {fmt(r['rmse_after_onset'], 3)} rad against "
                    f"{fmt(same['rmse_after_onset'], 3)} rad)" if same else "") + f"; {why}.")
    rule = mech["design_rule"]
    L.append("")
    L.append(f"**Design rule.** {rule['formula']} for the worst remaining effectiveness g_min = {fmt(rule['g_min'])} "
             "((71)): it keeps the products g·K_o of (L) at their design value down to g_min, and "
             f"λmin(K_o) = {fmt(rule['lambda_min'], 4)} > 1/2 stays within (40). At g_min (L) then has "
             + ", ".join(_c(z) for z in rule["loop_poles_at_g_min"]) + " 1/s.")
    ev = mech.get("evidence") or []
    if ev:
        L.append("")
        L.append("| actuator limits | gains | K_o (joint 2) | RMSE per joint (rad) | worst joint (rad) | diverged | stable |")
        L.append("|---|---|---|---|---|---|---|")
        for r in ev:
            L.append(f"| {r['actuator_limits']} | {r['gains']} | {fmt(np.asarray(r['K_o'])[1][1], 4)} | "
                     f"{' / '.join(fmt(x, 3) for x in r['rmse'])} | {fmt(r['rmse_max'], 3)} | {fmt(r['diverged'])}"
                     + (f" at {fmt(r['diverged_at_s'])} s" if r["diverged"] else "") + f" | {fmt(r['stable'])} |")
        tb = mech.get("torque_budget")
        if tb and tb["t_to_s"] > tb["t_from_s"]:
            L.append("")
            L.append(f"Torque budget of actuator {tb['joint']} after {fmt(tb['t_from_s'])} s (g = {fmt(tb['g'])}): the reference "
                     f"needs up to {fmt(tb['needed_peak_nm'], 3)} N·m applied (exact inverse dynamics with (68)–(69)), i.e. a "
                     f"command of {fmt(tb['command_needed_nm'], 3)} N·m; "
                     + "; ".join(f"the {k} limit ({fmt(tb['limits_nm'][k], 4)} N·m) lets at most "
                                 f"{fmt(tb['deliverable_nm'][k], 3)} N·m through"
                                 + ("" if tb["feasible"][k] else ", too little: no law can track the reference there, whatever its K_o")
                                 for k in ("generous", "puma")) + ".")
        gen = next((r for r in ev if r["actuator_limits"] == "generous" and r["gains"] != "Table I"), None)
        if gen:
            ok = (not gen["diverged"]) and gen["rmse_max"] is not None and gen["rmse_max"] <= ACCEPTANCE_RMSE_RAD
            st = ("" if gen["stable"] is None else
                  f", and the stability test says {'stable' if gen['stable'] else 'not stable'}")
            L.append("")
            L.append(f"With generous limits, Table I + the rule {'meets' if ok else 'misses'} the worst-joint RMSE ≤ "
                     f"{fmt(ACCEPTANCE_RMSE_RAD)} rad under (71) ({fmt(gen['rmse_max'], 3)} rad){st}.")
    return L
