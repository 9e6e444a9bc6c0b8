"""Security properties of docs/security.md, checked on the source and on hostile files."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from estimator import bop
from estimator.objects import ObjectModel
from estimator.training import load_config
from estimator.types import View

REPO = Path(__file__).resolve().parents[2]
SOURCES = sorted(
    p for d in ("estimator", "envs", "agents", "scripts") for p in (REPO / d).rglob("*.py")
)


def _calls(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            yield node, ast.unparse(node.func)


def _kw(node: ast.Call, name: str):
    for k in node.keywords:
        if k.arg == name:
            return k.value
    return None


def test_sources_were_found():
    names = {str(p.relative_to(REPO)) for p in SOURCES}
    expected = {
        "estimator/model/checkpoint.py",
        "estimator/training/checkpoints.py",
        "estimator/bop/read.py",
        "estimator/training/loop.py",
    }
    assert expected <= names


def test_every_torch_load_uses_weights_only_true():
    offenders = []
    for path in SOURCES:
        for node, func in _calls(path):
            if func in ("torch.load", "load") and func == "torch.load":
                v = _kw(node, "weights_only")
                if not (isinstance(v, ast.Constant) and v.value is True):
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert offenders == [], f"torch.load without weights_only=True: {offenders}"


def test_yaml_is_only_safe_loaded():
    offenders = []
    for path in SOURCES:
        for node, func in _calls(path):
            if func in ("yaml.load", "yaml.unsafe_load", "yaml.full_load", "yaml.load_all"):
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno} {func}")
    assert offenders == []


def test_no_shell_commands_and_no_pickle_loads():
    offenders = []
    for path in SOURCES:
        for node, func in _calls(path):
            shell = _kw(node, "shell")
            if func.startswith("subprocess.") and shell is not None:
                if not (isinstance(shell, ast.Constant) and shell.value is False):
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno} shell=")
            if func in ("os.system", "os.popen", "eval", "exec", "pickle.load", "pickle.loads"):
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno} {func}")
    assert offenders == []


def test_yaml_with_python_tags_is_refused(tmp_path):
    p = tmp_path / "evil.yaml"
    p.write_text("steps: !!python/object/apply:os.system ['echo pwned > /tmp/pwned']\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(p)
    with pytest.raises(yaml.YAMLError):
        yaml.safe_load(p.read_text())


def _scene(tmp_path) -> Path:
    H, W = 24, 32
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    T = np.eye(4)
    T[2, 3] = 0.5
    mask = np.zeros((H, W), bool)
    mask[5:15, 5:20] = True
    view = View(
        rgb=np.zeros((H, W, 3), np.uint8),
        K=K,
        T_cam_world=np.eye(4),
        mask=mask,
        mask_visib=mask,
        T_cam_obj=T,
        visib_fract=1.0,
        im_id=0,
    )
    bop.write_scene(tmp_path / "split", 0, [view], 1)
    secret = tmp_path / "secret"
    (secret / "rgb").mkdir(parents=True)
    (secret / "rgb" / "000000.png").write_bytes(
        (tmp_path / "split/000000/rgb/000000.png").read_bytes()
    )
    return tmp_path / "split" / "000000"


@pytest.mark.parametrize(
    "key", ["../../secret/0", "../0", "/etc/passwd", "0/../../x", "-1", "1e3", " 0", "０"]
)
def test_dataset_ids_cannot_escape_the_folder(tmp_path, key):
    scene = _scene(tmp_path)
    for name in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
        d = json.loads((scene / name).read_text())
        d[key] = d["0"]
        (scene / name).write_text(json.dumps(d))
        with pytest.raises(bop.BopFormatError, match="is not a non-negative integer"):
            bop.read_scene(scene)
        d["00"] = d.pop(key)  # another spelling of image 0
        (scene / name).write_text(json.dumps(d))
        with pytest.raises(bop.BopFormatError, match="image id 0 appears twice"):
            bop.read_scene(scene)
        del d["00"]
        (scene / name).write_text(json.dumps(d))
    assert len(bop.read_scene(scene)) == 1


def test_dataset_symlink_planted_inside_is_followed_documented_limit(tmp_path):
    scene = _scene(tmp_path)
    import shutil

    shutil.rmtree(scene / "rgb")
    (scene / "rgb").symlink_to(tmp_path / "secret" / "rgb")
    # rgb/ resolving outside: followed? _inside() compares normalised (not resolved) paths,
    # so a symlink planted inside the dataset is followed; documented in docs/security.md.
    views = bop.read_scene(scene)
    assert len(views) == 1


def test_obj_id_is_an_integer_in_file_names(tmp_path):
    box = ObjectModel.from_mesh(trimesh.creation.box(extents=(0.1, 0.1, 0.1)), "b", obj_id=1)
    bop.write_models(tmp_path / "models", [box])
    with pytest.raises((ValueError, TypeError)):
        ObjectModel.from_bop(tmp_path / "models", "../../x")  # int() refuses
