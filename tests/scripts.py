"""The command-line scripts under ``scripts/`` as modules, for tests of their functions."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` imported as the module ``scripts_<name>``, once (``main`` not run).

    Args:
        name: the script's file name without ``.py``, e.g. ``"ablate_realism"``.

    Raises:
        FileNotFoundError: no such script.
    """
    path = REPO / "scripts" / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"name: no script {path}")
    key = f"scripts_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module  # dataclasses and pickle look their module up by name
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[key]
        raise
    return module
