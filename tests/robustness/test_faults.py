"""Faults: SIGKILL + resume (slow, via scripts/fault_injection.py), disk full, corrupt files."""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.io import ensure_writable_dir
from estimator.training.checkpoints import atomic_torch_save
from tests.scripts import load_script

REPO = Path(__file__).resolve().parents[2]
fault_injection = load_script("fault_injection")


def test_integrity_check_detects_truncated_files(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "b.json").write_text(json.dumps({"0": [1, 2]}))
    atomic_torch_save({"step": 1}, tmp_path / "c.pt")
    (tmp_path / ".c.pt.123.tmp").write_bytes(b"torn")  # temps are allowed and skipped
    assert fault_injection.check_files(tmp_path) == 3
    for name in ("a.png", "b.json", "c.pt"):
        good = (tmp_path / name).read_bytes()
        (tmp_path / name).write_bytes(good[: len(good) // 2])
        with pytest.raises(fault_injection.FaultCheckError, match=name):
            fault_injection.check_files(tmp_path)
        (tmp_path / name).write_bytes(good)


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_disk_full_during_checkpoint_keeps_the_previous_one(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    atomic_torch_save({"step": 1}, path)
    monkeypatch.setattr(torch, "save", _enospc)
    with pytest.raises(OSError, match="No space left on device"):
        atomic_torch_save({"step": 2}, path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=True)["step"] == 1  # nothing lost, nothing torn
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temp left behind


def test_disk_full_during_dataset_write_leaves_no_partial_file(tmp_path, monkeypatch):
    import os

    from estimator import io

    real_fdopen = os.fdopen

    def full_fdopen(fd, mode="r", *a, **k):
        f = real_fdopen(fd, mode, *a, **k)
        if "w" in mode:
            f.write = _enospc
        return f

    monkeypatch.setattr(os, "fdopen", full_fdopen)
    with pytest.raises(OSError, match="No space left"):
        io.atomic_write_json(tmp_path / "scene_gt.json", {"0": []}, fsync=False)
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_disk_full_at_start_is_a_clear_error(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "mkstemp", _enospc)
    with pytest.raises(OSError, match=rf"out_dir: cannot write to the folder {tmp_path}"):
        ensure_writable_dir(tmp_path, "out_dir")


def test_read_only_folder_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match=r"run_dir: cannot write to the folder .*file/sub"):
        ensure_writable_dir(blocker / "sub", "run_dir")


@pytest.mark.slow
def test_sigkill_and_resume_dataset_estimator_ppo(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "fault_injection.py"),
            "--work",
            str(tmp_path),
            "--kills",
            "3",
            "--seed",
            "0",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    assert "FAIL" not in r.stdout
    for job in ("dataset", "estimator", "ppo"):
        assert f"{job}: all checks passed" in r.stdout
    assert r.stdout.count("ok   dataset kill") == 3
    assert r.stdout.count("ok   estimator kill") == 3
    assert r.stdout.count("ok   ppo kill") == 3
