"""The golden closed loops of ``puma560 run`` (tests/envs/golden_runs.py): each run is
bit-identical to the recorded one, or (on a CPU whose vectorised math rounds differently)
equal to 1e-9 relative."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import golden_runs  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(golden_runs.RUNS))
def test_golden_run(name):
    golden = json.loads(golden_runs.GOLDEN.read_text())
    verdict = golden_runs.compare(name, golden_runs.run_digest(golden_runs.RUNS[name]), golden)
    assert verdict in ("bit-identical", "within 1e-09"), verdict


def test_compare_tells_bit_identity_rounding_and_a_real_change():
    golden = {"hashes": {"r": ["abc"]}, "fingerprints": {"r": {"q": [1.0, 2.0]}}}
    assert golden_runs.compare("r", ("abc", {"q": [9.0, 9.0]}), golden) == "bit-identical"
    assert golden_runs.compare("r", ("x", {"q": [1.0 + 1e-12, 2.0]}), golden) == "within 1e-09"
    assert golden_runs.compare("r", ("x", {"q": [1.0 + 1e-6, 2.0]}), golden).startswith("numbers differ")
    assert golden_runs.compare("r", ("x", {"p": [1.0, 2.0]}), golden).startswith("arrays differ")
