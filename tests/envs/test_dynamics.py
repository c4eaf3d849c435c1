"""The MuJoCo plant against the Robotics Toolbox's Puma560 (issue 2, section 2 "Acceptance").

Two independent references:

* the toolbox's own M(q), g(q), h(q, qd) = C(q, qd) qd + g(q) at the reference cases of
  ``tests/data/puma560_toolbox.json`` (roboticstoolbox-python 1.5.0, ``models.DH.Puma560``);
* a plain numpy recursive Newton-Euler (Luh, Walker & Paul 1980, in the standard-DH form
  of Corke, *Robotics, Vision and Control*, 2nd ed., Section 9.1 and the toolbox's
  ``rne_dh``), written here from the JSON's DH table and link parameters only.  It is
  validated against the JSON cases first, then used at fresh random configurations.

Tolerance: 1e-6 relative to the largest entry of the reference (entries of M span 1e-21
to 4, so an element-wise relative test would be meaningless for the zeros).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from puma560.envs.model import ARMATURE, JOINT_NAMES, load_model

RTOL = 1e-6
GRAVITY = 9.81  # m/s^2 along -z of the base frame (the JSON's "about")


def assert_close(actual, expected, what=""):
    expected = np.asarray(expected, dtype=float)
    scale = max(np.abs(expected).max(), 1e-12)
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale, err_msg=what)


# --------------------------------------------------------------------------- numpy RNE oracle


def _rot_z(q):
    c, s = np.cos(q), np.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rne(links, q, qd, qdd, *, gravity=GRAVITY):
    """Joint torques tau = M(q) qdd + C(q, qd) qd + g(q) for a standard-DH arm.

    ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; link i's COM ``r`` and inertia
    ``diag(I_diag)`` (about the COM) are in DH frame i; the motor inertia adds
    ``G^2 Jm qdd_i``.  Gravity enters as a base acceleration of +g along z.
    """
    n = len(links)
    z0 = np.array([0.0, 0.0, 1.0])
    R = [_rot_z(q[i]) @ _rot_x(links[i]["alpha"]) for i in range(n)]  # frame i in frame i-1
    pstar = [np.array([L["a"], L["d"] * np.sin(L["alpha"]), L["d"] * np.cos(L["alpha"])]) for L in links]
    w = np.zeros(3)
    wd = np.zeros(3)
    vd = np.array([0.0, 0.0, gravity])
    F, N = [], []
    for i, L in enumerate(links):
        Rt = R[i].T
        wd = Rt @ (wd + z0 * qdd[i] + np.cross(w, z0 * qd[i]))
        w = Rt @ (w + z0 * qd[i])
        vd = np.cross(wd, pstar[i]) + np.cross(w, np.cross(w, pstar[i])) + Rt @ vd
        r = np.asarray(L["r"], dtype=float)
        vc = np.cross(wd, r) + np.cross(w, np.cross(w, r)) + vd
        inertia = np.diag(L["I_diag"])
        F.append(L["m"] * vc)
        N.append(inertia @ wd + np.cross(w, inertia @ w))
    tau = np.zeros(n)
    f = np.zeros(3)
    nn = np.zeros(3)
    for i in reversed(range(n)):
        Rn = R[i + 1] if i + 1 < n else np.eye(3)
        r = np.asarray(links[i]["r"], dtype=float)
        nn = Rn @ (nn + np.cross(Rn.T @ pstar[i], f)) + np.cross(pstar[i] + r, F[i]) + N[i]
        f = Rn @ f + F[i]
        tau[i] = nn @ (R[i].T @ z0) + links[i]["G"] ** 2 * links[i]["Jm"] * qdd[i]
    return tau


def oracle(links, q, qd):
    """(M, g, h) from the RNE: M column j = tau(q, 0, e_j) without gravity."""
    n = len(links)
    zeros = np.zeros(n)
    M = np.column_stack([rne(links, q, zeros, np.eye(n)[j], gravity=0.0) for j in range(n)])
    return M, rne(links, q, zeros, zeros), rne(links, q, qd, zeros)


def mujoco_dynamics(model, data, q, qd):
    """(M, g, h) as MuJoCo computes them: mj_fullM of qM, and qfrc_bias (qd = 0 for g)."""
    n = model.nv
    data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    M = np.zeros((n, n))
    mujoco.mj_fullM(model, data, M)
    g = data.qfrc_bias.copy()
    data.qvel[:] = qd
    mujoco.mj_forward(model, data)
    return M, g, data.qfrc_bias.copy()


@pytest.fixture(scope="module")
def arm6():
    m = load_model(6, joint_limits=False)
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def arm3():
    m = load_model(3, joint_limits=False)
    return m, mujoco.MjData(m)


def _random_states(toolbox, seed, count):
    rng = np.random.default_rng(seed)
    lim = np.array([L["qlim"] for L in toolbox["links"]])
    for _ in range(count):
        yield rng.uniform(lim[:, 0], lim[:, 1]), rng.uniform(-2.0, 2.0, 6)


# --------------------------------------------------------------------------- tests


def test_mujoco_equals_toolbox_reference_cases(toolbox, arm6):
    """Issue 2, section 2 acceptance, at the toolbox's cases (qz, qn, qr, qs, 4 random)."""
    m, d = arm6
    assert len(toolbox["cases"]) >= 8
    for case in toolbox["cases"]:
        M, g, h = mujoco_dynamics(m, d, case["q"], case["qd"])
        assert_close(M, case["M"], f"M at {case['name']}")
        assert_close(g, case["g"], f"g at {case['name']}")
        assert_close(h, case["h"], f"h at {case['name']}")
        # M is symmetric positive definite, as an inertia matrix must be
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0


def test_oracle_then_mujoco_at_random_configurations(toolbox, arm6):
    """The numpy RNE reproduces the toolbox's cases; then MuJoCo equals it at 20 fresh (q, qd)."""
    links = toolbox["links"]
    for case in toolbox["cases"]:  # the oracle itself is right...
        M, g, h = oracle(links, np.array(case["q"]), np.array(case["qd"]))
        assert_close(M, case["M"], f"oracle M at {case['name']}")
        assert_close(g, case["g"], f"oracle g at {case['name']}")
        assert_close(h, case["h"], f"oracle h at {case['name']}")
    m, d = arm6
    for q, qd in _random_states(toolbox, seed=20240601, count=20):  # ...and MuJoCo agrees with it
        M_ref, g_ref, h_ref = oracle(links, q, qd)
        M, g, h = mujoco_dynamics(m, d, q, qd)
        assert_close(M, M_ref, f"M at q={q}")
        assert_close(g, g_ref, f"g at q={q}")
        assert_close(h, h_ref, f"h at q={q}, qd={qd}")


def test_oracle_detects_a_wrong_parameter(toolbox):
    """The comparison can fail: 1 % more mass on link 3 moves g(qz) well past 1e-6."""
    links = [dict(L) for L in toolbox["links"]]
    links[2]["m"] *= 1.01
    _, g, _ = oracle(links, np.zeros(6), np.zeros(6))
    ref = np.array(toolbox["cases"][0]["g"])
    assert np.abs(g - ref).max() > 1e3 * RTOL * np.abs(ref).max()


def test_three_joint_model_is_the_top_left_block(toolbox, arm6, arm3):
    """Issue 2, section 3: joints 4-6 removed (not constrained): M3 = M6[:3, :3], h3 = h6[:3]."""
    m6, d6 = arm6
    m3, d3 = arm3
    assert (m3.nq, m3.nv, m3.nu) == (3, 3, 3)
    rng = np.random.default_rng(7)
    lim = np.array([L["qlim"] for L in toolbox["links"][:3]])
    for _ in range(10):
        q3 = rng.uniform(lim[:, 0], lim[:, 1])
        qd3 = rng.uniform(-2.0, 2.0, 3)
        M6, g6, h6 = mujoco_dynamics(m6, d6, np.r_[q3, 0, 0, 0], np.r_[qd3, 0, 0, 0])
        M3, g3, h3 = mujoco_dynamics(m3, d3, q3, qd3)
        assert_close(M3, M6[:3, :3], "M3")
        assert_close(g3, g6[:3], "g3")
        assert_close(h3, h6[:3], "h3")


def test_armature_is_reflected_motor_inertia(toolbox, arm6):
    """armature = G^2 Jm (the JSON's "about": joint-side motor inertia)."""
    m, _ = arm6
    expected = [L["G"] ** 2 * L["Jm"] for L in toolbox["links"]]
    for i, name in enumerate(JOINT_NAMES):
        dof = m.jnt_dofadr[m.joint(name).id]
        assert m.dof_armature[dof] == pytest.approx(expected[i], rel=1e-12)
    np.testing.assert_allclose(ARMATURE, expected, rtol=1e-12)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)  # friction is an env effect


def _body_inertia_tensor(m, body):
    """Inertia about the COM in the body frame (MuJoCo may re-diagonalise at compile)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[body])
    R = R.reshape(3, 3)
    return R @ np.diag(m.body_inertia[body]) @ R.T


def test_link_masses_coms_and_inertias_are_the_toolbox_ones(toolbox, arm6):
    """Body i carries DH frame i-1: COM = (a_i, 0, d_i) + Rx(alpha_i) r_i, inertia
    Rx(alpha_i) I_i Rx(alpha_i)^T, except the documented adjustments (models/puma560.xml header):
    link 1 gets 1e-3 kg on joint 1's axis and inertia 0.2 about the two other axes; A = 0.01 kg m^2
    of inertia about joint 3's axis moves from link 2 to link 3."""
    m, _ = arm6
    links = toolbox["links"]
    A = 0.01
    for i, L in enumerate(links, start=1):
        b = m.body(f"link{i}").id
        Rx = _rot_x(L["alpha"])
        com = np.array([L["a"], 0.0, L["d"]]) + Rx @ np.asarray(L["r"])
        inertia = Rx @ np.diag(L["I_diag"]) @ Rx.T
        if i == 1:
            assert L["m"] == 0.0 and m.body_mass[b] == pytest.approx(1e-3)
            np.testing.assert_allclose(m.body_ipos[b], [0.0, 0.0, L["d"]], atol=1e-12)  # on joint 1's axis
            z = np.array([0.0, 0.0, 1.0])  # joint 1's axis, in the body frame
            # only the inertia about the joint axis enters the dynamics: 0.35 as in the toolbox
            assert z @ _body_inertia_tensor(m, b) @ z == pytest.approx(z @ inertia @ z, rel=1e-12)
            continue
        assert m.body_mass[b] == pytest.approx(L["m"], rel=1e-12), f"mass of link{i}"
        np.testing.assert_allclose(m.body_ipos[b], com, atol=1e-12, err_msg=f"COM of link{i}")
        tensor = _body_inertia_tensor(m, b)
        if i in (2, 3):
            # joint 3's axis in this body's frame: z of DH frame 2, which is the link3 body frame
            # (link3's body frame = DH2) and, for link 2, DH2 = DH1 Tx(a2) has the same axes.
            z = np.array([0.0, 0.0, 1.0])
            moved = A * (np.eye(3) - np.outer(z, z))
            tensor = tensor + moved if i == 2 else tensor - moved
        np.testing.assert_allclose(tensor, inertia, atol=1e-12, err_msg=f"inertia of link{i}")
