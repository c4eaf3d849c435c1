"""Each law's docstring parameter table is its ``PARAMETERS`` (names and defaults).

The parameters are declared once per law, in its class's ``PARAMETERS``; the table in the
law's docstring (the class's, or else its module's) documents them.  This test reads every
registered controller's table (an RST simple table with the columns ``name``, ``default`` and
``meaning``) and checks that it names exactly the law's parameters with their defaults.

Table cells: ``lam, K1, K2`` with ``5, 3, 3`` (one default per name) or ``K1, K2`` with
``diag(3, 3, 3)`` (one default for all); a default is a number (``1.99``, ``1/3``), ``diag(...)``,
``True``/``False`` or a quoted string, optionally followed by a remark in parentheses
(``3 (= v0)``).  Defaults are compared after the law's own validation (so ``diag(5, 5, 5)`` is the
``K_o = 5`` of ``PARAMETERS`` and ``3`` is the per-joint gain ``[3, 3, 3]``).
"""

import inspect
import re
import sys

import numpy as np
import pytest

from puma560 import controllers
from puma560.controllers.base import _validate_param

N = 3


def _table(doc: str) -> list[tuple[str, str]]:
    """``(name cell, default cell)`` of each row of the docstring's ``name / default`` table."""
    lines = doc.splitlines()
    for k, line in enumerate(lines):
        if line.split()[:2] == ["name", "default"] and k >= 1 and set(lines[k - 1].strip()) <= {"=", " "}:
            rule = lines[k - 1]
            starts = [m.start() for m in re.finditer(r"=+", rule)]
            assert len(starts) >= 3, rule
            rows = []
            for row in lines[k + 2:]:
                if set(row.strip()) <= {"=", " "} and row.strip():
                    return rows
                name = row[starts[0]:starts[1]].strip()
                if not name:  # a continuation line of the meaning
                    continue
                rows.append((name, row[starts[1]:starts[2]].strip()))
            raise AssertionError("table not closed")
    return []


def _split(cell: str) -> list[str]:
    """Split at the commas outside parentheses."""
    parts, depth, cur = [], 0, ""
    for ch in cell:
        depth += ch == "("
        depth -= ch == ")"
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    return [*parts, cur.strip()]


def _value(text: str):
    text = re.sub(r"\s+\(.*\)$", "", text.strip())  # a remark: "3 (= v0)"
    if text in ("True", "False"):
        return text == "True"
    if text[:1] == text[-1:] == '"':
        return text[1:-1]
    m = re.fullmatch(r"diag\((.*)\)", text)
    if m:
        return np.diag([_value(v) for v in _split(m.group(1))])
    m = re.fullmatch(r"([-\d.]+)/([-\d.]+)", text)
    if m:
        return float(m.group(1)) / float(m.group(2))
    return float(text)


def documented_defaults(cls) -> dict:
    doc = inspect.getdoc(cls) or ""
    rows = _table(doc) or _table(sys.modules[cls.__module__].__doc__ or "")
    out = {}
    for names_cell, default_cell in rows:
        names, defaults = _split(names_cell), _split(default_cell)
        if len(defaults) == 1:
            defaults = defaults * len(names)
        assert len(defaults) == len(names), (cls.name, names_cell, default_cell)
        for name, default in zip(names, defaults):
            assert name not in out, (cls.name, f"{name} appears twice in the table")
            out[name] = _value(default)
    return out


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


@pytest.mark.parametrize("name", controllers.available())
def test_docstring_table_is_the_parameters(name):
    cls = controllers.controller_class(name)
    documented = documented_defaults(cls)
    assert documented, f"{cls.__name__} has no parameter table in its docstring or its module's"
    assert sorted(documented) == sorted(cls.PARAMETERS), name
    for key, spec in cls.PARAMETERS.items():
        doc_value = _validate_param(key, spec, documented[key], N)
        default = _validate_param(key, spec, spec.default, N)
        assert _same(doc_value, default), (name, key, documented[key], spec.default)


def test_every_law_in_the_package_is_registered():
    # "every controller in controllers/": no law class outside the registry (so none escapes the test)
    import pkgutil

    from puma560.controllers.base import Controller

    registered = {controllers.controller_class(n) for n in controllers.available()}
    for info in pkgutil.iter_modules(controllers.__path__):
        module = __import__(f"puma560.controllers.{info.name}", fromlist=["_"])
        for obj in vars(module).values():
            if isinstance(obj, type) and issubclass(obj, Controller) and obj is not Controller \
                    and obj.__module__ == module.__name__:
                assert obj in registered, obj


def test_the_parser_catches_a_wrong_default():
    doc = """x

    ===========  =======  =====
    name         default  meaning
    ===========  =======  =====
    lam, K1      5, 4     a
                          continued
    anti_windup  True     b
    ===========  =======  =====
    """
    assert _table(inspect.cleandoc(doc)) == [("lam, K1", "5, 4"), ("anti_windup", "True")]
    assert _value("3 (= v0)") == 3.0 and _value('"paper"') == "paper" and _value("1/3") == 1.0 / 3.0
    np.testing.assert_array_equal(_value("diag(5, 5, 5)"), np.diag([5.0, 5.0, 5.0]))
