"""``puma560 sensitivity``: each variant changes exactly the documented env setting."""

import json

import pytest

from puma560.benchmarks import sensitivity
from puma560.benchmarks.cli import main


def test_variants_build_envs_with_the_documented_settings():
    from puma560.benchmarks.evaluate import make_env

    env = make_env("Puma560-v0", dict(sensitivity.VARIANTS["dt_10ms"]), duration=0.1)
    assert env.unwrapped.control_dt == 0.01 and env.unwrapped.n_substeps == 10
    env = make_env("Puma560-v0", dict(sensitivity.VARIANTS["literal_reference"]), duration=0.1)
    assert env.unwrapped.reference.reading == "literal"
    env = make_env("Puma560-v0", dict(sensitivity.VARIANTS["friction_sign"]), duration=0.1)
    assert env.unwrapped.friction.joint3_viscous_sign == 1.0


def test_unknown_variant_is_rejected():
    with pytest.raises(ValueError, match="available"):
        sensitivity.run_sensitivity(variants=["nope"], duration=0.01, workers=1, progress=False)


def test_short_run_writes_json_and_markdown(tmp_path):
    out = tmp_path / "sens"
    assert main(["sensitivity", "--duration", "0.05", "--workers", "1", "--variants", "baseline,friction_sign",
                 "--out", str(out)]) == 0
    data = json.loads((out / "sensitivity.json").read_text())
    assert len(data["rows"]) == 2 * 2 * len(sensitivity.CONTROLLERS)
    text = (out / "sensitivity.md").read_text()
    for row in data["rows"]:
        assert f"{row['rmse_mean']:.3g}" in text  # the table is generated from the rows
