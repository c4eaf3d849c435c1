"""Loading the PUMA 560 MJCF model, with 3 or 6 active joints.

The file ``models/puma560.xml`` holds all six joints.  The paper's task (Section V)
uses joints 1-3 with joints 4-6 held at 0; we remove those dofs with
:class:`mujoco.MjSpec` rather than holding them with soft equality constraints,
so that the 3-joint inertia matrix is exactly the top-left 3x3 block of the
6-joint one at q4 = q5 = q6 = 0.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import mujoco
import numpy as np

__all__ = [
    "MODEL_PATH",
    "JOINT_NAMES",
    "JOINT_LIMITS",
    "ARMATURE",
    "PUMA_TORQUE_LIMITS",
    "load_model",
    "model_xml",
]


def _find_model_path() -> Path:
    env = os.environ.get("PUMA560_MODEL")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "models" / "puma560.xml", here / "puma560.xml"):
        if candidate.exists():
            return candidate
    return here.parent / "models" / "puma560.xml"


#: Path of the MJCF file (override with the ``PUMA560_MODEL`` environment variable).
MODEL_PATH: Path = _find_model_path()

#: Joint names in model order; joint ``i`` (1-based, as in the paper) is ``JOINT_NAMES[i-1]``.
JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))

#: Toolbox joint limits (qlim), rad, shape (6, 2).
JOINT_LIMITS = np.array(
    [
        [-2.792526803190927, 2.792526803190927],
        [-0.7853981633974483, 3.9269908169872414],
        [-3.9269908169872414, 0.7853981633974483],
        [-1.9198621771937625, 2.9670597283903604],
        [-1.7453292519943295, 1.7453292519943295],
        [-4.642575810304916, 4.642575810304916],
    ]
)
JOINT_LIMITS.flags.writeable = False

#: Approximate continuous joint-torque limits of the real PUMA 560 (N*m), as commonly
#: quoted in the trajectory-planning literature from Unimation's motor and gear data.
PUMA_TORQUE_LIMITS = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
PUMA_TORQUE_LIMITS.flags.writeable = False

#: Reflected motor inertia G^2 Jm per joint (kg m^2), as put in the joints' ``armature``.
ARMATURE = np.array(
    [0.784029968642, 2.324814845, 0.576873331938, 0.19079062612368, 0.17070629165700002, 0.19406450566800004]
)
ARMATURE.flags.writeable = False


def _check_active_joints(active_joints) -> None:
    if active_joints not in (3, 6) or isinstance(active_joints, bool):
        raise ValueError(f"active_joints must be 3 or 6, got {active_joints!r}")


def _spec(active_joints: int) -> mujoco.MjSpec:
    """The model's spec with the dofs (and motors) of joints ``active_joints+1..6`` removed."""
    spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
    for name in JOINT_NAMES[active_joints:]:
        spec.delete(spec.actuator(name.replace("joint", "motor")))
        spec.delete(spec.joint(name))
    return spec


@functools.lru_cache(maxsize=None)
def model_xml(active_joints: int = 3) -> str:
    """MJCF text of the model with ``active_joints`` (3 or 6) joints kept."""
    _check_active_joints(active_joints)
    return _spec(active_joints).to_xml()


def load_model(
    active_joints: int = 3,
    *,
    timestep: float | None = None,
    joint_limits: bool = True,
) -> mujoco.MjModel:
    """Compile the PUMA 560 model.

    Parameters
    ----------
    active_joints : {3, 6}
        3 keeps joints 1-3 (the paper's task) and removes the dofs of joints 4-6,
        which stay at 0 exactly.  6 gives the full arm.
    timestep : float, optional
        Physics step in s (the file's default is 0.001).
    joint_limits : bool
        Whether MuJoCo enforces the toolbox joint ranges as limit constraints.

    Returns
    -------
    mujoco.MjModel
        ``nq == nv == nu == active_joints``; dof ``i`` is joint ``i + 1``.
    """
    _check_active_joints(active_joints)
    model = _spec(active_joints).compile()
    if timestep is not None:
        if not (np.isfinite(timestep) and timestep > 0):
            raise ValueError(f"timestep must be a positive finite number of seconds, got {timestep!r}")
        model.opt.timestep = timestep
    if not joint_limits:
        model.jnt_limited[:] = 0
    return model
