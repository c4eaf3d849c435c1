"""Tracking, effort, chattering and fault-recovery metrics of one episode.

Every function takes arrays of shape ``(T, n)`` (T samples, n joints) and returns one
value per joint, ``(n,)``.

Definitions
-----------
``rmse``            ``sqrt(mean_k e[k]^2)`` per joint, rad: the paper's E1-E3 (Tables II-III).
``max_abs_error``   ``max_k |e[k]|``, rad.
``rms_torque``      ``sqrt(mean_k tau[k]^2)``, N m (commanded torque).
``chattering``      total variation of the torque per second,
                    ``sum_{k>=1} |tau[k] - tau[k-1]| / ((T - 1) dt)``, N m/s.  A smooth torque
                    ``A sin(2 pi f t)`` scores ``4 A f`` (e.g. 0.4 A for the 10-s period of the
                    reference (70)); switching at the sample rate scores up to ``2 A / dt``.
``recovery_time``   after a fault onset ``t0``: the time from ``t0`` until ``|e|`` enters the
                    band and stays in it until the end of the window (the next onset or the end
                    of the run); 0 if ``|e|`` never leaves the band; ``inf`` if it is outside
                    the band at the end of the window (not recovered).
band (default)      per joint ``max(2 * RMSE of e over the 5 s before t0, 1e-3 rad)``: "back to
                    the pre-fault accuracy", with a floor of 1 mrad so that a controller that
                    tracks to 1e-5 rad is not asked to recover to 2e-5 rad.
``stable``,         the stability test of one run, defined in ONE place: the docstring of
``limit_cycle``     :func:`stability` (the report and the README refer to it).

Samples of a diverged run: the env reports the step that diverged with the last finite
observation repeated (``info["diverged"]``), so that row is no measurement; every metric
of a diverged run covers the rows before it.  A run that diverges in its first step has
no sample: its RMSEs are NaN (``null`` in JSON), never 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "rmse",
    "max_abs_error",
    "rms_torque",
    "chattering",
    "recovery_band",
    "recovery_time",
    "detect_fault_onsets",
    "episode_metrics",
    "stability",
    "STABILITY_FIELDS",
    "forced_frequencies",
    "rmse_windows",
    "velocity_rmse",
    "BAND_FACTOR",
    "BAND_FLOOR_RAD",
    "BAND_WINDOW_S",
]

#: Recovery band: factor on the pre-fault RMSE, its floor (rad), and the pre-fault window (s).
BAND_FACTOR = 2.0
BAND_FLOOR_RAD = 1e-3
BAND_WINDOW_S = 5.0

#: The stability test (every constant is explained in :func:`stability`).
STABILITY_WINDOW_S = 8.0
STABILITY_SETTLE_S = 2.0
STABILITY_MIN_WINDOW_S = 2.0
ERROR_BOUND_RAD = 1.0
GROWTH_FACTOR = 2.0
GROWTH_FLOOR_RAD = 1e-3
LIMIT_CYCLE_AMPLITUDE_RAD = 0.01
LIMIT_CYCLE_SHARE = 0.5
LIMIT_CYCLE_DECAY = 0.5
LIMIT_CYCLE_BAND = 2.0 ** 0.5
LIMIT_CYCLE_MAX_FRACTION = 0.25
LSTSQ_RCOND = 1e-6
FORCED_HARMONICS = 10
#: The lines of the load (69), Hz: cos t, sin t (1 rad/s) and cos^2 t, sin t cos t (2 rad/s).
LOAD_LINES_HZ = (1.0 / (2.0 * np.pi), 2.0 / (2.0 * np.pi))
#: Length of the ``last_5s`` RMSE window, s.
LAST_WINDOW_S = 5.0


#: The stability test's fields of an episode's metrics (:func:`stability`), as the rows of
#: ``puma560 paper``, ``puma560 run`` and the sweep carry them.
STABILITY_FIELDS = ("stable", "stability_reasons", "limit_cycle", "limit_cycle_joints", "limit_cycle_amplitude",
                    "limit_cycle_frequency_hz", "error_growth", "stability_window_s", "peak_torque",
                    "saturation_fraction", "over_rating", "rmse_windows")


def _as_2d(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be (T,) or (T, n), found shape {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{name} is empty (T = 0 samples)")
    return a


def rmse(e: Any) -> np.ndarray:
    """Root-mean-square of ``e`` per joint, ``sqrt(mean_k e[k]^2)``, ``(T, n) -> (n,)``."""
    e = _as_2d(e, "e")
    return np.sqrt(np.mean(e * e, axis=0))


def max_abs_error(e: Any) -> np.ndarray:
    """``max_k |e[k]|`` per joint, ``(T, n) -> (n,)``."""
    return np.max(np.abs(_as_2d(e, "e")), axis=0)


def rms_torque(tau: Any) -> np.ndarray:
    """Root-mean-square torque per joint, N m, ``(T, n) -> (n,)``."""
    return rmse(_as_2d(tau, "tau"))


def chattering(tau: Any, dt: float) -> np.ndarray:
    """Total variation of the torque per second, N m/s, ``(T, n) -> (n,)``.

    ``sum_{k=1}^{T-1} |tau[k] - tau[k-1]| / ((T - 1) dt)``; 0 for a single sample.
    """
    tau = _as_2d(tau, "tau")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sample period in s, found {dt!r}")
    if tau.shape[0] < 2:
        return np.zeros(tau.shape[1])
    return np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / ((tau.shape[0] - 1) * dt)


def recovery_band(
    t: Any, e: Any, onset: float, *, factor: float = BAND_FACTOR, floor: float = BAND_FLOOR_RAD,
    window_s: float = BAND_WINDOW_S,
) -> np.ndarray:
    """Per-joint band ``max(factor * RMSE(e over [onset - window_s, onset)), floor)``, rad."""
    t = np.asarray(t, dtype=np.float64)
    e = _as_2d(e, "e")
    pre = (t >= onset - window_s) & (t < onset)
    if not pre.any():
        return np.full(e.shape[1], float(floor))
    return np.maximum(factor * rmse(e[pre]), floor)


def recovery_time(t: Any, e: Any, onset: float, band: Any, *, end: float | None = None) -> np.ndarray:
    """Time after ``onset`` until ``|e|`` is back within ``band`` for good, s, per joint.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times, s.
    e : ndarray, shape (T, n)
        Tracking error, rad.
    onset : float
        Fault onset, s.
    band : float or ndarray (n,)
        Half-width of the band, rad.
    end : float, optional
        End of the window (exclusive; default: after the last sample), e.g. the next onset.

    Returns
    -------
    ndarray, shape (n,)
        ``t_r - onset`` where ``t_r`` is the first sample of the window from which on every
        ``|e| <= band``; 0 if no sample of the window is outside the band; ``inf`` if the
        last sample of the window is outside (not recovered); ``inf`` for an empty window.
    """
    t = np.asarray(t, dtype=np.float64)
    e = _as_2d(e, "e")
    if t.shape != (e.shape[0],):
        raise ValueError(f"t must have shape ({e.shape[0]},) to match e, found {t.shape}")
    band = np.broadcast_to(np.asarray(band, dtype=np.float64), (e.shape[1],))
    win = t >= onset
    if end is not None:
        win &= t < end
    idx = np.flatnonzero(win)
    out = np.full(e.shape[1], np.inf)
    if idx.size == 0:
        return out
    outside = np.abs(e[idx]) > band  # (W, n)
    for j in range(e.shape[1]):
        bad = np.flatnonzero(outside[:, j])
        if bad.size == 0:
            out[j] = 0.0
        elif bad[-1] == idx.size - 1:
            out[j] = np.inf
        else:
            out[j] = t[idx[bad[-1] + 1]] - onset
    return out


def detect_fault_onsets(t: Any, fault_active: Any, *, dt: float | None = None) -> list[dict[str, Any]]:
    """Onsets read from ``fault_active`` ``(T, n)``: ``[{"onset_s", "joints"}]``, sorted.

    Row ``k`` of ``fault_active`` describes control interval ``k``, ``[t[k] - dt, t[k])``,
    with gamma(t) evaluated at its start (``info["fault_active"]`` of the env).  A joint's
    onset is the start ``t[k] - dt`` of the first interval where it turns active (after
    being inactive, or in the first interval): an abrupt fault of onset 20 s (gamma > 0 for
    t >= 20) is reported at 20 s.  Joints turning on at the same time form one onset.
    ``dt`` defaults to ``t[1] - t[0]``.
    """
    t = np.asarray(t, dtype=np.float64)
    act = np.asarray(fault_active, dtype=bool)
    if act.ndim == 1:
        act = act[:, None]
    if act.shape[0] == 0:
        return []
    if dt is None:
        dt = float(t[1] - t[0]) if t.size > 1 else float(t[0])
    prev = np.vstack([np.zeros((1, act.shape[1]), dtype=bool), act[:-1]])
    rising = act & ~prev
    events: dict[float, list[int]] = {}
    for k, j in zip(*np.nonzero(rising)):
        onset = round(float(t[k]) - dt, 9)
        events.setdefault(onset, []).append(int(j) + 1)
    return [{"onset_s": o, "joints": sorted(set(js))} for o, js in sorted(events.items())]


def _valid_steps(result: Any) -> int:
    """Rows of ``result`` that are measurements: all of them, or all but the last (the
    step that diverged repeats the last finite observation) when the run diverged."""
    k = int(result.t.shape[0])
    return max(k - 1, 0) if bool(result.diverged) else k


def forced_frequencies(fundamentals_hz: Any, *, harmonics: int = FORCED_HARMONICS, nyquist_hz: float = np.inf) -> np.ndarray:
    """The forced lines ``k f`` for every fundamental ``f`` and ``k = 1..harmonics``, Hz,
    sorted, below ``nyquist_hz`` (duplicates within 1e-9 Hz removed)."""
    f = np.asarray([x for x in np.atleast_1d(np.asarray(fundamentals_hz, dtype=np.float64)) if x > 0 and np.isfinite(x)])
    if f.size == 0:
        return np.zeros(0)
    lines = np.sort((f[:, None] * np.arange(1, int(harmonics) + 1)[None, :]).ravel())
    lines = lines[lines < nyquist_hz]
    keep = np.ones(lines.size, dtype=bool)
    keep[1:] = np.diff(lines) > 1e-9
    return lines[keep]


def _reference_frequency_hz(result: Any) -> float:
    """Frequency of the env's reference (70), Hz, from the result's ``env_kwargs``."""
    from puma560.envs.reference import READINGS

    reading = (getattr(result, "env_kwargs", None) or {}).get("reference", "pi_t_over_5")
    if not isinstance(reading, str) or reading not in READINGS:
        reading = "pi_t_over_5"  # a custom reference: the caller passes its frequency in forcing_hz
    return READINGS[reading] / (2.0 * np.pi)


def _oscillation(t: np.ndarray, e: np.ndarray, forced: np.ndarray, dt: float) -> list[dict[str, Any]]:
    """Per joint: the dominant oscillation of ``e`` at a frequency the forcing does not drive
    (the procedure of :func:`stability`, item 4)."""
    m = len(t)
    L = m * dt
    tc = t - t[0]
    cols = [np.ones_like(tc), tc / L]
    for f in forced:
        w = 2.0 * np.pi * f * tc
        cols += [np.cos(w), np.sin(w)]
    X = np.column_stack(cols)
    detrended = e - X[:, :2] @ np.linalg.lstsq(X[:, :2], e, rcond=None)[0]
    # The columns are close to collinear (more low-frequency lines than a window of L s
    # resolves): singular values below LSTSQ_RCOND x the largest are dropped, so that the
    # fit cannot cancel huge coefficients into content away from the forced lines.
    resid = e - X @ np.linalg.lstsq(X, e, rcond=LSTSQ_RCOND)[0]
    nfft = 1 << int(np.ceil(np.log2(8 * m)))
    freqs = np.fft.rfftfreq(nfft, dt)
    allowed = (freqs >= 2.0 / L) & (freqs <= LIMIT_CYCLE_MAX_FRACTION / dt)
    for f in forced:
        allowed &= np.abs(freqs - f) > 1.0 / L
    spec = np.abs(np.fft.rfft(resid * np.hanning(m)[:, None], n=nfft, axis=0))
    full = np.fft.rfftfreq(m, dt)
    R = np.fft.rfft(resid, axis=0)
    half = m // 2
    out = []
    for j in range(e.shape[1]):
        if not allowed.any() or half < 4:
            out.append({"frequency_hz": None, "amplitude_halves": None, "share": None})
            continue
        f_star = float(freqs[int(np.argmax(np.where(allowed, spec[:, j], -1.0)))])
        band = (full >= f_star / LIMIT_CYCLE_BAND) & (full <= f_star * LIMIT_CYCLE_BAND)
        rb = np.fft.irfft(np.where(band, R[:, j], 0.0), n=m)
        # share of the error's power over W (mean and linear trend removed, forced lines not)
        r = detrended[:, j]
        power = float(np.mean(r * r))
        share = float(np.mean(rb * rb)) / power if power > 0 else 0.0
        halves = [float(np.sqrt(2.0 * np.mean(rb[:half] ** 2))), float(np.sqrt(2.0 * np.mean(rb[half:] ** 2)))]
        out.append({"frequency_hz": f_star, "amplitude_halves": halves, "share": min(share, 1.0)})
    return out


def rmse_windows(t: Any, e: Any, onsets: list[float], *, last_s: float = LAST_WINDOW_S) -> dict[str, list[float] | None]:
    """Per-joint RMSE over the windows of :func:`stability` (``None`` where a window is empty).

    ``pre_onset`` ``[0, first onset)`` (the whole run without an onset); ``between_onsets``
    ``[first onset, last onset)`` (None with fewer than two distinct onsets); ``post_onset``
    ``[last onset, end]`` (None without an onset); ``last_5s`` the last ``last_s`` seconds,
    ``(t_end - last_s, t_end]``.
    """
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    if e.ndim == 1:
        e = e[:, None]
    ons = sorted(float(o) for o in onsets)

    def win(mask):
        return rmse(e[mask]).tolist() if mask.any() else None

    if t.size == 0:
        return {"pre_onset": None, "between_onsets": None, "post_onset": None, "last_5s": None}
    return {
        "pre_onset": win(t < ons[0]) if ons else win(np.ones(t.size, dtype=bool)),
        "between_onsets": win((t >= ons[0]) & (t < ons[-1])) if len(ons) > 1 and ons[-1] > ons[0] else None,
        "post_onset": win(t >= ons[-1]) if ons else None,
        "last_5s": win(t > t[-1] - last_s),
    }


def stability(
    result: Any,
    *,
    fault_onsets: list[float] | None = None,
    forcing_hz: Any = (),
    action_limits: Any = None,
    rated_torque: Any = None,
    window_s: float = STABILITY_WINDOW_S,
    amplitude_rad: float = LIMIT_CYCLE_AMPLITUDE_RAD,
) -> dict[str, Any]:
    """The stability test of one run, and its torque and windowed-RMSE facts.

    This docstring is the one definition of "stable" and "limit cycle" in the project; the
    report (``benchmarks/paper/report.py``) and the README say "stable" only where it says so.

    Analysis window W
        The last ``window_s`` = 8 s of the run, starting no earlier than 2 s
        (``STABILITY_SETTLE_S``) after the last fault onset: ``[32, 40]`` s for the paper's
        40-s runs (last onset 30 s).  Shorter than 2 s (``STABILITY_MIN_WINDOW_S``): the test
        is not evaluated (``stable`` and ``limit_cycle`` are None) unless the run diverged.
    Forced lines
        Known periodic inputs: the reference (70) (0.1 Hz for the default reading,
        1/(10 pi^2) Hz for ``literal``, read from the env's kwargs) with its harmonics ``k f``,
        ``k = 1..10`` (``FORCED_HARMONICS``: the plant's nonlinearity, M(q), the friction (68)
        and the fault phi_1 of (71), all functions of q ~ q_d, maps the reference into its
        harmonics); the two lines of the load (69), 1/(2 pi) and 2/(2 pi) Hz (cos t, sin t
        and cos^2 t, sin t cos t); and the lines the caller adds in ``forcing_hz`` (e.g. a
        sine disturbance's frequency, an intermittent fault's ``k / period``; see
        :func:`forced_frequencies`).  An error at these lines is forced, not a limit cycle.
    ``stable`` is True when all of:

    1. **not diverged**: the env did not report a divergence and every error sample is finite;
    2. **bounded**: ``max |e_j|`` over W is at most 1 rad (``ERROR_BOUND_RAD``, the amplitude
       of the reference (70): a larger error is no longer tracking);
    3. **not growing**: on every joint, ``max |e_j|`` over the second half of W is at most
       2x (``GROWTH_FACTOR``) that over the first half, or below 1 mrad
       (``GROWTH_FLOOR_RAD``).  (An exponential growth of rate s > ln 2 / (W/2), 0.17 1/s for
       W = 8 s, fails.  A forced sine of the reference's 10-s period reaches at least 0.95 of
       its peak in any 4-s half, so its ratio stays below 1.06; an RMS ratio would not.)
    4. **no limit cycle**: no joint has a sustained dominant oscillation above 0.01 rad
       (``LIMIT_CYCLE_AMPLITUDE_RAD``) at a frequency the forcing does not drive.  Per joint,
       ``e_j`` over W is regressed on a constant, a linear trend and cos/sin at every forced
       line (least squares, singular values below 1e-6 of the largest dropped); the
       residual's dominant frequency f* is the peak of its Hann-windowed amplitude spectrum
       over the frequencies with at least two periods in W (``f >= 2/L``, L the length of W),
       at most a quarter of the sample rate and more than one resolution ``1/L`` from every
       forced line.  The oscillation is the residual band-passed to ``[f*/sqrt 2, f* sqrt 2]``
       (``LIMIT_CYCLE_BAND``); its amplitude in a stretch of W is ``sqrt(2) x`` its RMS there
       (the A of ``A sin(2 pi f* t)``).  A limit cycle is: amplitude >= 0.01 rad in **each
       half** of W (sustained), the second half's at least 0.5x (``LIMIT_CYCLE_DECAY``) the
       first's (not a decaying transient), and the oscillation carrying at least half
       (``LIMIT_CYCLE_SHARE``) of the power of ``e_j`` over W (mean and trend removed): it
       dominates the error, rather than being the spill-over of a large forced error (whose
       higher harmonics of the reference pass the 10th) or broadband noise.
       Blind spots: an oscillation within ``1/L`` of a forced line (for the paper's runs,
       L = 8 s: everything below about 1.1 Hz) is attributed to the forcing; one that carries
       less power than the forced error it rides on is not reported.
       ``limit_cycle_amplitude`` is the second half's amplitude (the oscillation's size at
       the end of the run) and ``limit_cycle_frequency_hz`` is f*.

    Torque beyond the rated torques does not make a run unstable: it is reported by
    ``peak_torque`` and ``over_rating``.

    Parameters
    ----------
    result : EpisodeResult
        Needs ``t``, ``e`` (= q - q_d), ``tau``, ``diverged``, ``control_dt``, and for the
        defaults ``fault_active``, ``env_kwargs`` and ``action_limits``.
    fault_onsets : list of float, optional
        Fault onsets, s (default: read from ``result.fault_active``).
    forcing_hz : sequence of float
        Extra forced lines, Hz (the reference's and the load's are always included).
    action_limits : array (n,), optional
        The env's torque limits, N m (default ``result.action_limits``); None: no
        ``saturation_fraction``.
    rated_torque : array (n,), optional
        Default: the PUMA 560's rated torques (``envs.puma560_env.PUMA_TORQUE_LIMITS``).
    window_s, amplitude_rad : float
        W's length and the limit-cycle amplitude threshold (defaults above).

    Returns
    -------
    dict
        ``stable`` (bool or None), ``stability_reasons`` (why not stable: a list of
        "diverged", "non-finite error", "error above bound", "error growing", "limit cycle"),
        ``limit_cycle`` (bool or None), ``limit_cycle_joints`` (1-based),
        ``limit_cycle_amplitude`` (rad) and ``limit_cycle_frequency_hz`` (per joint: the
        dominant unforced oscillation A and f*, whether or not it passes the test; None where
        not evaluated), ``error_growth`` (per joint, max |e| second half / first half),
        ``stability_window_s`` ([start, end] of W or None), ``forced_lines_hz`` (the
        forced lines used), ``peak_torque`` (per joint, max |commanded torque| over the run, N m),
        ``saturation_fraction`` (per joint, share of the steps with the command at the env's
        limit), ``over_rating`` (peak torque above the rated torque on some joint),
        ``rmse_windows`` (:func:`rmse_windows`).
    """
    from puma560.envs.puma560_env import PUMA_TORQUE_LIMITS

    k = _valid_steps(result)
    t = np.asarray(result.t, dtype=np.float64)[:k]
    e = np.asarray(result.e, dtype=np.float64)[:k]
    tau = np.asarray(result.tau, dtype=np.float64)[:k]
    if e.ndim == 1:
        e, tau = e[:, None], tau.reshape(-1, 1) if tau.ndim == 1 else tau
    n = e.shape[1]
    dt = float(result.control_dt)
    if not (isinstance(window_s, (int, float)) and window_s > 0):
        raise ValueError(f"window_s must be a positive duration in s, found {window_s!r}")
    if not (isinstance(amplitude_rad, (int, float)) and amplitude_rad > 0):
        raise ValueError(f"amplitude_rad must be a positive amplitude in rad, found {amplitude_rad!r}")
    if fault_onsets is None:
        fa = np.asarray(result.fault_active)[:k]
        onsets = [ev["onset_s"] for ev in detect_fault_onsets(t, fa, dt=dt)] if k else []
    else:
        onsets = sorted(float(o) for o in fault_onsets)
    extra = np.atleast_1d(np.asarray(forcing_hz, dtype=np.float64))
    if extra.ndim != 1 or not np.all(np.isfinite(extra) & (extra > 0)):
        raise ValueError(f"forcing_hz must be a list of positive frequencies in Hz, found {forcing_hz!r}")
    lines = forced_frequencies([_reference_frequency_hz(result)])
    lines = forced_frequencies(np.concatenate([lines, LOAD_LINES_HZ, extra]), harmonics=1, nyquist_hz=0.5 / dt)

    limits = action_limits if action_limits is not None else getattr(result, "action_limits", None)
    rated = np.asarray(rated_torque if rated_torque is not None else PUMA_TORQUE_LIMITS[:n], dtype=np.float64)
    out: dict[str, Any] = {}
    if k:
        peak = np.max(np.abs(tau), axis=0)
        out["peak_torque"] = peak.tolist()
        out["over_rating"] = bool(np.any(peak > rated))
        if limits is not None:
            lim = np.broadcast_to(np.asarray(limits, dtype=np.float64), (n,))
            out["saturation_fraction"] = np.mean(np.abs(tau) >= lim * (1.0 - 1e-12), axis=0).tolist()
        else:
            out["saturation_fraction"] = None
    else:
        out.update(peak_torque=[None] * n, over_rating=None, saturation_fraction=[None] * n if limits is not None else None)
    out["rmse_windows"] = rmse_windows(t, e, onsets)

    reasons: list[str] = []
    if result.diverged:
        reasons.append("diverged")
    if k and not np.all(np.isfinite(e)):
        reasons.append("non-finite error")
    end = float(t[-1]) if k else 0.0
    start = end - float(window_s)
    if onsets:
        start = max(start, onsets[-1] + STABILITY_SETTLE_S)
    in_w = (t - dt >= start - 1e-9) if k else np.zeros(0, dtype=bool)  # intervals [t - dt, t) inside W
    length = float(np.count_nonzero(in_w)) * dt
    lc_fields = {"limit_cycle": None, "limit_cycle_joints": [], "limit_cycle_amplitude": [None] * n,
                 "limit_cycle_frequency_hz": [None] * n, "error_growth": [None] * n, "stability_window_s": None,
                 "forced_lines_hz": lines.tolist()}
    if length >= STABILITY_MIN_WINDOW_S and not reasons:
        tw, ew = t[in_w], e[in_w]
        lc_fields["stability_window_s"] = [float(tw[0] - dt), float(tw[-1])]
        if np.max(np.abs(ew)) > ERROR_BOUND_RAD:
            reasons.append("error above bound")
        half = len(tw) // 2
        m1, m2 = np.max(np.abs(ew[:half]), axis=0), np.max(np.abs(ew[half:]), axis=0)
        lc_fields["error_growth"] = (m2 / np.maximum(m1, 1e-300)).tolist()
        if np.any((m2 > GROWTH_FACTOR * m1) & (m2 > GROWTH_FLOOR_RAD)):
            reasons.append("error growing")
        osc = _oscillation(tw, ew, lines, dt)
        joints = []
        for j, o in enumerate(osc):
            lc_fields["limit_cycle_frequency_hz"][j] = o["frequency_hz"]
            if o["amplitude_halves"] is None:
                continue
            a1, a2 = o["amplitude_halves"]
            lc_fields["limit_cycle_amplitude"][j] = a2
            if min(a1, a2) >= amplitude_rad and a2 >= LIMIT_CYCLE_DECAY * a1 and o["share"] >= LIMIT_CYCLE_SHARE:
                joints.append(j + 1)
        lc_fields["limit_cycle"] = bool(joints)
        lc_fields["limit_cycle_joints"] = joints
        if joints:
            reasons.append("limit cycle")
        out["stable"] = not reasons
    else:
        out["stable"] = False if reasons else None
    out["stability_reasons"] = reasons
    out.update(lc_fields)
    return out


def episode_metrics(result: Any, *, fault_onsets: list[float] | None = None, forcing_hz: Any = (),
                    action_limits: Any = None) -> dict[str, Any]:
    """All metrics of an :class:`~benchmarks.evaluate.EpisodeResult`.

    Parameters
    ----------
    result : EpisodeResult
    fault_onsets : list of float, optional
        Fault onset times, s.  Default: read from ``result.fault_active`` (see
        :func:`detect_fault_onsets`).
    forcing_hz, action_limits
        Passed to :func:`stability`.

    Returns
    -------
    dict
        ``rmse``, ``max_abs_error`` (rad), ``rms_torque`` (N m), ``chattering`` (N m/s): lists
        per joint over the whole run; ``rmse_mean`` (mean over joints), ``rmse_max``;
        ``faults``: per onset ``{"onset_s", "joints", "window_end_s", "rmse_before",
        "rmse_after", "band", "recovery_s"}`` (before: from the previous onset or 0 to the
        onset; after: from the onset to the next onset or the end; ``recovery_s`` is None
        where not recovered); ``diverged``, ``diverged_at_s``, ``steps``, ``duration_s``,
        ``wall_s``; and every field of :func:`stability` (``stable``, ``limit_cycle``,
        ``peak_torque``, ``saturation_fraction``, ``over_rating``, ``rmse_windows``, ...).
        On a diverged episode the metrics cover the steps before the divergence only
        (``diverged`` says so); with no such step the error and torque metrics are NaN
        (``null`` in JSON), never 0.
    """
    k = _valid_steps(result)
    t_all = result.t
    t, e, tau = result.t[:k], result.e[:k], result.tau[:k]
    n = result.e.shape[1] if result.e.ndim == 2 else 1
    if fault_onsets is None:
        events = detect_fault_onsets(t_all, result.fault_active, dt=result.control_dt)
    else:
        events = [{"onset_s": float(o), "joints": None} for o in sorted(fault_onsets)]
    nan = [float("nan")] * n
    out: dict[str, Any] = {
        "rmse": rmse(e).tolist() if k else nan,
        "max_abs_error": max_abs_error(e).tolist() if k else nan,
        "rms_torque": rms_torque(tau).tolist() if k else nan,
        "chattering": chattering(tau, result.control_dt).tolist() if k else nan,
    }
    out["rmse_mean"] = float(np.mean(out["rmse"]))
    out["rmse_max"] = float(np.max(out["rmse"]))
    faults = []
    onsets = [ev["onset_s"] for ev in events]
    for i, ev in enumerate(events):
        onset = ev["onset_s"]
        begin = onsets[i - 1] if i > 0 else -np.inf
        end = onsets[i + 1] if i + 1 < len(onsets) else None
        before = (t >= begin) & (t < onset)
        after = (t >= onset) & (t < end if end is not None else True)
        if k:
            band = recovery_band(t, e, onset)
            rec = recovery_time(t, e, onset, band, end=end)
        else:
            band, rec = np.full(n, np.nan), np.full(n, np.inf)
        faults.append({
            "onset_s": onset,
            "joints": ev["joints"],
            "window_end_s": end if end is not None else (float(t_all[-1]) if t_all.size else onset),
            "rmse_before": rmse(e[before]).tolist() if before.any() else None,
            "rmse_after": rmse(e[after]).tolist() if after.any() else None,
            "band": band.tolist(),
            "recovery_s": [None if not np.isfinite(x) else float(x) for x in rec],
        })
    out["faults"] = faults
    out["diverged"] = bool(result.diverged)
    out["diverged_at_s"] = float(t_all[-1]) if result.diverged and t_all.size else None
    out["steps"] = int(result.steps)
    out["duration_s"] = float(result.steps * result.control_dt)
    out["wall_s"] = float(result.wall_s)
    out.update(stability(result, fault_onsets=onsets, forcing_hz=forcing_hz, action_limits=action_limits))
    return out


def velocity_rmse(result: Any) -> np.ndarray | None:
    """RMSE of the velocity the law used against the true velocity at the same instant,
    per joint, rad/s: ``rmse(qd_estimate - qd_start)`` (:class:`benchmarks.evaluate.EpisodeResult`).
    None when the law used the exact velocity (no measurement model, ``velocity="measured"``)."""
    est = getattr(result, "qd_estimate", None)
    if est is None or len(est) == 0:
        return None
    return rmse(est - result.qd_start)
