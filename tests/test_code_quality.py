"""The default test run also lints the tree and runs the pure modules' docstring examples."""

from __future__ import annotations

import doctest
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

PURE_MODULES = (
    "estimator.geometry",
    "estimator.metrics",
    "estimator.io",
    "estimator.imaging",
    "estimator.types",
    "estimator.volume",
    "estimator.evaluation.intervals",
    "estimator.calibration",
    "estimator.analytic",
    "estimator.bop",
    "envs.camera",
)
"""Modules of pure functions whose ``Example:`` sections are executed (``--doctest-modules``)."""


@pytest.mark.parametrize("name", PURE_MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(module, name)
    # a package face re-exports its submodules' functions: run those modules' examples
    for sub in getattr(module, "__path__", []) and sorted(Path(module.__path__[0]).glob("*.py")):
        tests += finder.find(importlib.import_module(f"{name}.{sub.stem}"), f"{name}.{sub.stem}")
    for t in tests:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0, f"{name}: no docstring examples found"
    assert result.failed == 0, f"{result.failed} failing docstring examples in {name}"


def test_ruff_check_is_clean():
    out = subprocess.run(
        [sys.executable, "-m", "ruff", "check", str(REPO)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
