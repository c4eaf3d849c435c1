"""Run every test of this directory in its own tmp_path: MuJoCo appends its warnings (e.g. on
the divergence tests) to MUJOCO_LOG.TXT in the working directory, and tests must not write
into the working tree."""

import pytest


@pytest.fixture(autouse=True)
def _cwd_in_tmp_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
