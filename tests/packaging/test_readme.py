"""The README's code blocks run as written (issue 14, item 5).

Every ```python block runs in a fresh interpreter from an empty directory outside the
repository, so it can only use what ``pip install`` gives (the ``puma560`` package, its
registered ids, its package data).  Every ``puma560 ...`` command of a ```sh block runs from
a directory holding a copy of ``examples/`` (the README runs them "from the repository
root", where ``examples.my_controller:make`` is importable); ``make`` lines are the set-up
contract itself and are what CI runs, so they are not re-run here.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```(\w+)\n(.*?)```", README, flags=re.S)
PYTHON = [code for lang, code in BLOCKS if lang == "python"]
COMMANDS = [line for lang, code in BLOCKS if lang == "sh"
            for line in code.replace("\\\n", " ").splitlines() if line.strip().startswith("puma560 ")]
PUMA560 = Path(sys.executable).with_name("puma560")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.pop("PYTHONPATH", None)  # nothing from the checkout but what the install provides
    return env


def test_the_readme_has_blocks():
    assert len(PYTHON) >= 3 and len(COMMANDS) >= 4, (len(PYTHON), COMMANDS)


@pytest.mark.slow
@pytest.mark.parametrize("code", PYTHON, ids=[f"python-{i}" for i in range(len(PYTHON))])
def test_python_block_runs_outside_the_repository(code, tmp_path):
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"README block failed:\n{code}\n--- stderr ---\n{proc.stderr[-3000:]}"


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS, ids=[f"sh-{i}" for i in range(len(COMMANDS))])
def test_sh_command_runs(command, tmp_path):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    argv = shlex.split(command.split("#")[0])
    assert argv[0] == "puma560"
    proc = subprocess.run([str(PUMA560), *argv[1:]], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"README command failed: {command}\n--- stderr ---\n{proc.stderr[-3000:]}"
