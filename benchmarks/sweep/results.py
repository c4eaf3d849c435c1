"""The sweep's results file, ``results.csv``: its columns and its reader (see :mod:`benchmarks.sweep`).

One module below both the sweep (which appends rows) and its report
(:mod:`benchmarks.sweep.report`, which reads them), so neither imports the other.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["ENV_ID", "N_JOINTS", "RESULT_COLUMNS", "DETERMINISTIC_COLUMNS", "ResultsRepairWarning", "read_results"]

#: The env every scenario runs on (friction (68) on; the faults and disturbances are the scenario's).
ENV_ID = "Puma560-v0"
N_JOINTS = 3
RESULT_COLUMNS = (
    "scenario_index", "scenario_id", "policy", "seed", "episode_seed", "duration_s", "n_steps", "diverged",
    "rmse_mean", *(f"rmse_{j + 1}" for j in range(N_JOINTS)), "max_abs_error", "recovery_s", "recovered",
    "n_faults", "fault_types", "scenario", "stable", "limit_cycle", "limit_cycle_amplitude",
    "limit_cycle_frequency_hz", "peak_torque", "saturation_fraction", "over_rating", "rmse_windows", "wall_s", "cpu_s",
    "error",
)
#: Columns holding JSON (per-joint lists, the RMSE windows).
_JSON_COLUMNS = ("limit_cycle_amplitude", "limit_cycle_frequency_hz", "peak_torque", "saturation_fraction",
                 "rmse_windows")
#: Columns that must be equal between backends and reruns (everything but timing).
DETERMINISTIC_COLUMNS = tuple(c for c in RESULT_COLUMNS if c not in ("wall_s", "cpu_s"))


class ResultsRepairWarning(UserWarning):
    """``results.csv`` was damaged (a cut last record) or held a repeated row; what was done is in the message."""


#: Columns left empty in the row of a task that failed with an error (see ``error``).
_METRIC_COLUMNS = ("n_steps", "diverged", "rmse_mean", *(f"rmse_{j + 1}" for j in range(N_JOINTS)), "max_abs_error")


def _parse_row(row: Mapping[str, str]) -> dict[str, Any]:
    """Types of a csv row (raises on a malformed row)."""
    out: dict[str, Any] = dict(row)
    failed = row["error"] != ""
    for key in ("scenario_index", "seed", "episode_seed", "n_steps", "n_faults"):
        out[key] = None if (failed and key == "n_steps" and row[key] == "") else int(row[key])
    for key in ("duration_s", "rmse_mean", *(f"rmse_{j + 1}" for j in range(N_JOINTS)), "max_abs_error", "wall_s",
                "cpu_s"):
        # an empty metric: a failed task, or no finite sample (benchmarks.metrics gives null)
        out[key] = None if (key in _METRIC_COLUMNS and row[key] == "") else float(row[key])
    for key in ("diverged", "recovered", "stable", "limit_cycle", "over_rating"):
        if row[key] not in ("True", "False", "") or (key == "diverged" and row[key] == "" and not failed):
            raise ValueError(f"{key}={row[key]!r}")
        out[key] = None if row[key] == "" else row[key] == "True"
    out["recovery_s"] = None if row["recovery_s"] == "" else float(row["recovery_s"])
    out["scenario"] = json.loads(row["scenario"])
    for key in _JSON_COLUMNS:
        out[key] = None if row[key] == "" else json.loads(row[key])
    out["error"] = row["error"] or None
    return out


def _records(text: str):
    """``(values, end)`` of every CSV record of ``text``, ``end`` the offset just after it
    (a record may span several physical lines: a quoted field can hold line breaks).
    Stops with ``(None, start)`` at a record that is not valid CSV (it runs to the end)."""
    pos = [0]

    def lines():
        for line in io.StringIO(text, newline=""):
            pos[0] += len(line)
            yield line

    reader = csv.reader(lines(), strict=True)
    start = 0
    while True:
        try:
            values = next(reader)
        except StopIteration:
            return
        except csv.Error:
            yield None, start
            return
        yield values, pos[0]
        start = pos[0]


def read_results(path: str | os.PathLike, *, repair: bool = False) -> list[dict[str, Any]]:
    """Rows of a sweep's ``results.csv``, typed (see :data:`RESULT_COLUMNS`).

    The file is parsed as whole CSV records (a record may span several physical lines).
    A trailing partial record (an interruption mid-write, cut at any byte: it does not end
    in a line break, is not valid CSV or does not parse) is dropped with a
    :class:`ResultsRepairWarning`, however many lines it spans; a cut header counts as an
    empty file.  A row that repeats the (scenario_index, policy) of an earlier one is
    dropped with a warning if its deterministic columns are equal (never counted twice),
    and refused (``ValueError``) if they differ.  With ``repair=True`` the dropped text is
    also removed from the file (atomically), so that appending continues on a clean
    record.  A malformed row elsewhere, or a different header, raises ``ValueError``.
    """
    import warnings

    from puma560.benchmarks.io import atomic_write_text

    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return []
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(data) - 3:  # not a character cut at the very end
            raise ValueError(f"{path}: not UTF-8 text at byte {exc.start} ({exc.reason}); not a results file?") from None
        text = data[: exc.start].decode("utf-8")  # the partial character belongs to the cut last record
    records = list(_records(text))
    notes: list[str] = []
    rows: list[dict[str, Any]] = []
    spans: list[tuple[int, int]] = []  # (start, end) of every record kept, the header first
    first: dict[tuple[int, str], tuple[int, dict]] = {}
    header_text = ",".join(RESULT_COLUMNS)
    start = 0
    for k, (values, end) in enumerate(records):
        last = k == len(records) - 1
        if k == 0:
            if values is not None and tuple(values) == RESULT_COLUMNS and text[:end].endswith("\n"):
                spans.append((0, end))
                start = end
                continue
            if last and not text.endswith("\n") and header_text.startswith(text.rstrip("\r")):
                notes.append(f"dropped a cut header ({len(text)} characters)")  # nothing was written yet
                break
            shown = values if values is not None else text[:200]
            raise ValueError(f"{path}: unexpected header {shown}; expected {list(RESULT_COLUMNS)} "
                             "(a results.csv of another version?)")
        try:
            if values is None:
                raise ValueError("not valid CSV")
            if not text[:end].endswith("\n"):
                raise ValueError("no line break at its end")
            if len(values) != len(RESULT_COLUMNS):
                raise ValueError(f"{len(values)} fields, expected {len(RESULT_COLUMNS)}")
            row = _parse_row(dict(zip(RESULT_COLUMNS, values)))
        except (ValueError, KeyError, json.JSONDecodeError) as exc:
            if last:
                n_lines = text[start:].count("\n") + (not text.endswith("\n"))
                notes.append(f"dropped a partial last record ({len(text) - start} characters on {n_lines} "
                             f"line(s): {exc}); its run is done again")
                break
            raise ValueError(f"{path}: record {k + 1} is malformed ({exc}); only the last record may be cut") from None
        key = (row["scenario_index"], row["policy"])
        if key in first:
            j, other = first[key]
            if any(other[c] != row[c] for c in DETERMINISTIC_COLUMNS):
                raise ValueError(
                    f"{path}: records {j + 1} and {k + 1} both hold scenario {key[0]}, policy {key[1]!r}, with "
                    "different results; the folder mixes two sweeps: use another --out, or delete one of them"
                )
            notes.append(f"record {k + 1} repeats scenario {key[0]}, policy {key[1]!r} of record {j + 1}; "
                         "counted once")
        else:
            first[key] = (k, row)
            rows.append(row)
            spans.append((start, end))
        start = end
    if notes:
        action = "removed from the file" if repair else "ignored"
        warnings.warn(f"{path}: " + "; ".join(notes) + f" ({action})", ResultsRepairWarning, stacklevel=2)
        if repair:
            kept = "".join(text[a:b] for a, b in spans)
            if kept:
                atomic_write_text(path, kept)
            else:
                path.unlink()
    return rows
