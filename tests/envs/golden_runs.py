"""Golden closed-loop runs of ``puma560 run``: SHA-256 of the saved trajectory (every
array of the ``.npz``, and its metadata without the wall time) for several configurations, recorded with the code of main at
dc07dac (before the effect kernel).  Slow (about a minute): run by hand,

    .venv/bin/python tests/envs/golden_runs.py           # compare with golden_runs.json
    .venv/bin/python tests/envs/golden_runs.py --record  # only when a change is intended
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).with_name("golden_runs.json")
SCENARIO = {"faults": [{"type": "stuck", "joint": 3, "onset": 2.0, "end": 3.0},
                       {"type": "intermittent", "joint": 1, "kind": "bias", "value": 9.0, "period": 0.7,
                        "duty": 0.4, "onset": 1.0}],
            "disturbances": [{"type": "paper_load"}, {"type": "random", "joint": 2, "std": 2.0},
                             {"type": "sine", "joint": 1, "amplitude": 3.0, "frequency": 1.0},
                             {"type": "step", "joint": 2, "value": 5.0, "onset": 1.5},
                             {"type": "impulse", "joint": 3, "value": 40.0, "onset": 2.5, "duration": 0.05},
                             {"type": "constant", "joint": 1, "value": -2.0},
                             {"type": "payload", "mass": 2.0, "onset": 3.2}]}
#: name -> command-line arguments of `puma560 run`
RUNS = {
    "v0_ctc": ["--policy", "ctc", "--env", "Puma560-v0", "--duration", "4"],
    "fault_afismc_do": ["--policy", "afismc_do", "--env", "Puma560Fault-v0", "--duration", "40"],
    "fault_pid_puma": ["--policy", "pid", "--env", "Puma560Fault-v0", "--duration", "40",
                       "--env-kwargs", json.dumps({"action_limits": "puma"})],
    "scenario_seed3_nftsmc": ["--policy", "nftsmc", "--env", "Puma560-v0", "--duration", "4", "--seed", "3",
                              "--env-kwargs", json.dumps({**SCENARIO, "friction": "toolbox"})],
    "sensor_measurement_ctc": ["--policy", "ctc", "--env", "Puma560Fault-v0", "--duration", "4", "--seed", "1",
                               "--env-kwargs", json.dumps({
                                   "measurement": {"noise_std": 1e-4, "velocity": "tachometer"},
                                   "faults": [{"type": "sensor_bias", "joint": 2, "value": 0.01, "onset": 1.0},
                                              {"type": "gain", "joint": 2, "value": 0.3, "onset": 2.0,
                                               "rate": 3.0}]})],
}


def run_hash(args: list[str]) -> str:
    exe = Path(sys.executable).with_name("puma560")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "traj.npz"
        subprocess.run([str(exe), "run", *args, "--no-progress", "--save-trajectory", str(path)], check=True,
                       stdout=subprocess.DEVNULL)
        h = hashlib.sha256()
        with np.load(path, allow_pickle=False) as z:
            for key in sorted(z.files):
                a = z[key]
                if key == "__meta__":  # without the wall time
                    meta = json.loads(str(a))
                    meta.pop("wall_s", None)
                    a = np.array(json.dumps(meta, sort_keys=True))
                h.update(key.encode() + a.dtype.str.encode() + a.tobytes())
        return h.hexdigest()


if __name__ == "__main__":
    hashes = {name: run_hash(args) for name, args in RUNS.items()}
    if "--record" in sys.argv:
        GOLDEN.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(hashes)} runs in {GOLDEN}")
    else:
        golden = json.loads(GOLDEN.read_text())
        bad = [k for k in golden if hashes.get(k) != golden[k]]
        print("differ:", bad or "none")
        sys.exit(1 if bad else 0)
