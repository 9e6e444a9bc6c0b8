"""README's commands and examples run, so they cannot rot (and those of ``docs/results/``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
RESULTS = sorted((REPO / "docs" / "results").glob("*.md"))
"""The results pages README's "At a glance" links to."""


def _python_blocks(text: str = README) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def _local_links(text: str) -> list[str]:
    """Markdown link targets that are paths in the repository (no URLs, no bare anchors)."""
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    return [t.split("#")[0] for t in targets if not t.startswith(("http", "#"))]


def test_readme_and_results_pages_link_to_files_that_exist():
    assert RESULTS, "docs/results/ is empty"
    for page, text in [(REPO / "README.md", README)] + [(p, p.read_text()) for p in RESULTS]:
        for target in _local_links(text):
            assert (page.parent / target).exists(), f"{page.name}: broken link {target}"
    for page in RESULTS:
        assert f"docs/results/{page.name}" in README, f"README does not link {page.name}"


def test_readme_has_exactly_the_two_setup_commands_and_ci_runs_the_test_one():
    setup = re.search(r"## Two commands\n+```bash\n(.*?)```", README, flags=re.S)
    assert setup is not None, "README: the '## Two commands' block is missing"
    commands = [line.split("#")[0].strip() for line in setup.group(1).splitlines()]
    assert [c for c in commands if c] == ["make demo", "make test"]
    makefile = (REPO / "Makefile").read_text()
    for target in ("demo", "test"):
        assert re.search(rf"^{target}: venv$", makefile, flags=re.M), target
    ci = [ln for ln in (REPO / ".ci" / "run").read_text().splitlines() if ln and ln[0] != "#"]
    assert ci[-1] == "make test"


def test_readme_examples_run(tmp_path):
    blocks = _python_blocks() + [b for p in RESULTS for b in _python_blocks(p.read_text())]
    assert len(_python_blocks()) >= 4
    if not (REPO / "checkpoints" / "estimator-mug.pt").is_file():
        pytest.skip("shipped checkpoints missing")
    work = tmp_path / "work"
    work.mkdir()
    for name in ("checkpoints", "configs"):
        (work / name).symlink_to(REPO / name)
    (tmp_path / "shared").symlink_to(REPO.parent / "shared")  # "../shared" from the cwd
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["OMP_NUM_THREADS"] = "1"
    for i, code in enumerate(blocks):
        lmo = (REPO.parent / "shared" / "data" / "lmo").is_dir()
        if "scene_realism" in code and not lmo:
            continue  # renders the LM-O meshes
        if "../shared/data/lmo" in code and not lmo:
            if "lmo = " not in code:
                continue  # a block on the LM-O frames alone
            code = code[: code.index("lmo = ")]  # the LM-O sample is optional
        proc = subprocess.run(
            [sys.executable, "-c", "import torch; torch.set_num_threads(1)\n" + code],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, f"README example {i + 1} failed:\n{proc.stderr[-3000:]}"
