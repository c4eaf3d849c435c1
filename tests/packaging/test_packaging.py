"""Packaging hygiene (issue 16, item 6): metadata against the pins, LICENSE, CITATION.cff,
the CLI's logging levels and its one progress-flag spelling."""

from __future__ import annotations

import argparse
import importlib.metadata
import logging
import tomllib
from pathlib import Path

import pytest
import yaml
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PINS = {line.split("==")[0].strip().lower().replace("_", "-"): line.split("==")[1].strip()
        for line in (ROOT / "constraints.txt").read_text().splitlines() if "==" in line and not line.startswith("#")}


def test_requires_python_admits_only_pythons_the_pins_support():
    """Every pinned package installed here states its Requires-Python (PEP 345); ours must be
    at least as strict: the lowest Python we admit must satisfy each of them."""
    ours = SpecifierSet(PYPROJECT["project"]["requires-python"])
    lowest = min((Version(f"3.{m}") for m in range(8, 20) if Version(f"3.{m}") in ours))
    checked = 0
    for name in PINS:
        try:
            theirs = importlib.metadata.metadata(name).get("Requires-Python")
        except importlib.metadata.PackageNotFoundError:
            continue
        if theirs:
            checked += 1
            assert lowest in SpecifierSet(theirs), f"{name}=={PINS[name]} needs Python {theirs}; we say {ours}"
    assert checked > 10
    assert Version("3.10") not in ours  # numpy 2.4 needs 3.11


def test_moviepy_is_a_test_extra_only():
    core = {Requirement(r).name for r in PYPROJECT["project"]["dependencies"]}
    test = {Requirement(r).name for r in PYPROJECT["project"]["optional-dependencies"]["test"]}
    assert "moviepy" not in core and "moviepy" in test


def test_license_and_citation():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "WITHOUT WARRANTY OF ANY KIND" in text
    assert PYPROJECT["project"]["license"] == "MIT"
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software" and cff["license"] == "MIT"
    assert cff["version"] == PYPROJECT["project"]["version"]
    paper = next(r for r in cff["references"] if r["type"] == "article")
    # the title as the paper's text gives it (first line of /work/shared/paper, quoted in README)
    assert paper["title"] == ("Adaptive Fuzzy Integral Sliding Mode Control for Robust Fault Tolerant Control of "
                              "Robot Manipulators with Disturbance Observer")
    assert [a["family-names"] for a in paper["authors"]] == ["Van", "Ge", "Ceglarek"]


@pytest.fixture
def restore_log_levels():
    from puma560.benchmarks.cli import _HANDLER, LOGGERS

    before = {name: logging.getLogger(name).level for name in LOGGERS}
    yield
    for name, level in before.items():
        logging.getLogger(name).setLevel(level)
        logging.getLogger(name).removeHandler(_HANDLER)


@pytest.mark.parametrize("argv, level", [([], logging.INFO), (["-v"], logging.DEBUG), (["-q"], logging.WARNING),
                                         (["-qq"], logging.ERROR)])
def test_cli_verbosity(argv, level, tmp_path, capsys, restore_log_levels):
    from puma560.benchmarks.cli import main

    out = tmp_path / "r.json"
    rc = main([*argv, "run", "--policy", "ctc", "--env", "Puma560-v0", "--duration", "0.01", "--out", str(out)])
    assert rc == 0 and out.exists()
    assert logging.getLogger("puma560").level == level
    err = capsys.readouterr().err
    assert ("wrote" in err) == (level <= logging.INFO)
    # after the subcommand too
    assert main(["run", *argv, "--policy", "ctc", "--env", "Puma560-v0", "--duration", "0.01", "--out", str(out)]) == 0
    assert logging.getLogger("puma560").level == level


def test_one_progress_flag_spelling():
    """Every command takes --progress / --no-progress (args.progress); train keeps its old
    --no-progress-bar as a hidden, deprecated alias."""
    from puma560.benchmarks.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        flags = {s for a in p._actions for s in a.option_strings}
        progress_like = {f for f in flags if "progress" in f}
        if not progress_like:
            continue
        assert {"--progress", "--no-progress"} <= progress_like, name
        assert progress_like - {"--progress", "--no-progress"} <= {"--no-progress-bar"}, name
    run = sub.choices["run"]
    assert run.parse_args(["--policy", "x", "--env", "y"]).progress is False
    assert run.parse_args(["--policy", "x", "--env", "y", "--progress"]).progress is True
    paper = sub.choices["paper"]
    assert paper.parse_args([]).progress is True and paper.parse_args(["--no-progress"]).progress is False
    train = sub.choices["train"]
    base = ["--algo", "sac", "--env", "Puma560-v0"]
    assert train.parse_args(base).progress is True
    assert train.parse_args([*base, "--no-progress-bar"]).progress is False
    assert train.parse_args([*base, "--no-progress"]).progress is False
