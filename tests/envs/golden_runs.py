"""Golden closed-loop runs of ``puma560 run``: for several configurations, the SHA-256 of the
saved trajectory (every array of the ``.npz``, and its metadata without the wall time) and a
fingerprint of its numbers (per array: the sum and the sum of magnitudes).  The hashes were
recorded with the code of main at dc07dac (before the effect kernel);
``tests/envs/test_golden_runs.py`` runs this (slow, about a minute).

A run passes when its hash is a recorded one (bit-identical), or else when its fingerprint
agrees with the recorded one to 1e-9 relative.  Why both: ``scenario_seed3_nftsmc``'s hash,
recorded on an earlier machine, is not reproduced on this AMD EPYC one, neither by the code of
the commit that recorded it (ad35a0a) nor by main's, which give the same arrays here; its hash
of this machine is recorded beside it.  The likely cause is the CPU: NumPy's vectorised
``power`` (NFTSMC's ``|x|**a``, used by no other law of the five) has CPU-specific SIMD paths
(e.g. with and without AVX-512) that may round the last bit differently.  The fingerprints were
recorded on this machine.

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


def run_digest(args: list[str]) -> tuple[str, dict[str, list[float]]]:
    """The hash and the fingerprint of the trajectory that ``puma560 run args`` saves."""
    exe = Path(sys.executable).with_name("puma560")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "traj.npz"
        subprocess.run([str(exe), "run", *args, "--no-progress", "--save-trajectory", str(path)], check=True,
                       stdout=subprocess.DEVNULL)
        h = hashlib.sha256()
        prints = {}
        with np.load(path, allow_pickle=False) as z:
            for key in sorted(z.files):
                a = z[key]
                if key == "__meta__":  # without the wall time
                    meta = json.loads(str(a))
                    meta.pop("wall_s", None)
                    a = np.array(json.dumps(meta, sort_keys=True))
                elif a.dtype.kind in "fc":
                    prints[key] = [float(np.nansum(a)), float(np.nansum(np.abs(a)))]
                h.update(key.encode() + a.dtype.str.encode() + a.tobytes())
        return h.hexdigest(), prints


def run_hash(args: list[str]) -> str:
    return run_digest(args)[0]


def compare(name: str, digest: tuple[str, dict[str, list[float]]], golden: dict, rtol: float = 1e-9) -> str:
    """"bit-identical", "within 1e-9" or a description of the difference."""
    h, prints = digest
    if h in golden["hashes"][name]:
        return "bit-identical"
    ref = golden["fingerprints"][name]
    if set(ref) != set(prints):
        return f"arrays differ: {sorted(set(ref) ^ set(prints))}"
    bad = [k for k in ref if not np.allclose(prints[k], ref[k], rtol=rtol, atol=1e-300)]
    return f"within {rtol:g}" if not bad else f"numbers differ beyond {rtol:g} in {bad}"


if __name__ == "__main__":
    digests = {name: run_digest(args) for name, args in RUNS.items()}
    if "--record" in sys.argv:
        GOLDEN.write_text(json.dumps({"hashes": {k: [d[0]] for k, d in digests.items()},
                                      "fingerprints": {k: d[1] for k, d in digests.items()}},
                                     indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(digests)} runs in {GOLDEN}")
    else:
        golden = json.loads(GOLDEN.read_text())
        verdicts = {k: compare(k, digests[k], golden) for k in golden["hashes"]}
        print(json.dumps(verdicts, indent=1))
        sys.exit(0 if all(v in ("bit-identical", "within 1e-09") for v in verdicts.values()) else 1)
