"""Same inputs, same bits, whatever the BLAS thread count (the nominal model's fit)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import hashlib, numpy as np
from puma560.controllers.nominal import NominalModel
n = NominalModel(3)
rng = np.random.default_rng(0)
q, qd = rng.normal(size=(64, 3)), rng.normal(size=(64, 3))
M, b = n.dynamics(q, qd)
print(hashlib.sha256(n.regressor.tobytes() + M.tobytes() + b.tobytes()).hexdigest())
"""


def _digest(threads: int) -> str:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": str(threads), "OMP_NUM_THREADS": str(threads),
           "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    return out.stdout.strip()


def test_regressor_and_batched_dynamics_do_not_depend_on_blas_threads():
    assert _digest(1) == _digest(2)
