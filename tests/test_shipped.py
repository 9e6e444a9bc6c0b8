"""The shipped model files: each in ``checkpoints/manifest.json``, intact, and for its object.

A file added to ``checkpoints/`` without ``scripts/ship.py``, a manifest entry whose file is
gone, a hash or size that no longer matches, or a model whose stored object, objective or
config disagree with its name fails here, before a user's ``make demo`` or evaluation does.
``checkpoints/candidates/`` (models under measurement, not loaded by default, with their own
manifest) is held to the same checks; ``checkpoints/estimator-real-lmo-<object>.pt`` (the models
for real frames, issue 16) are the candidates they were measured as, with the run-time settings
they were measured with stored in them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
import yaml

from estimator import manifest
from estimator.objects import LMO_NAMES, ObjectModel
from estimator.types import same_object

REPO = Path(__file__).resolve().parents[1]
CHECKPOINTS = REPO / "checkpoints"
CANDIDATES = "candidates"  # models under measurement (issue 16), with their own manifest
FOLDERS = ("", CANDIDATES)


def _entries(folder: str) -> dict:
    path = CHECKPOINTS / folder / manifest.MANIFEST_NAME
    return json.loads(path.read_text()) if path.is_file() else {}


# "name" or "candidates/name" -> its manifest entry
ENTRIES = {
    f"{folder}/{name}".lstrip("/"): entry
    for folder in FOLDERS
    for name, entry in _entries(folder).items()
}
MODELS = sorted(name for name in ENTRIES if name.endswith(".pt"))
NAME = re.compile(
    r"^(estimator|estimator-nview|estimator-real|pvnet|estimator-realism|estimator-finetune-realism"
    r"|estimator-finetune-plain3|estimator-lite-finetune|pvnet-realism)"
    r"-(mug|lmo-(?P<lmo>[a-z]+))\.pt$"
)


@pytest.mark.parametrize("folder", FOLDERS)
def test_the_folder_and_the_manifest_list_the_same_files(folder):
    root = CHECKPOINTS / folder
    if folder and not root.exists():
        pytest.skip(f"no checkpoints/{folder}/")
    skip = {manifest.MANIFEST_NAME} | (set() if folder else {CANDIDATES})  # not models
    on_disk = {f"{folder}/{p.name}".lstrip("/") for p in root.iterdir() if p.name not in skip}
    listed = {name for name in ENTRIES if (Path(name).parent.name or "") == folder}
    assert on_disk == listed, (
        f"in checkpoints/{folder} but not in its manifest: {sorted(on_disk - listed)}; "
        f"in the manifest but missing: {sorted(listed - on_disk)}"
    )
    assert all((root / p).is_file() for p in (Path(n).name for n in listed))


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_every_shipped_file_matches_its_entry(name):
    path = CHECKPOINTS / name
    entry = manifest.verify(path)  # raises on a hash mismatch
    assert entry is not None
    assert entry["bytes"] == path.stat().st_size
    assert path.stat().st_size < 16 * 2**20, "shipped files stay a few MB"
    config = entry.get("config")
    assert config and (REPO / config).is_file(), f"{name}: its config {config!r} is not in the repo"
    assert config in entry["command"], f"{name}: the command does not use its config"


@pytest.mark.parametrize("name", MODELS)
def test_every_shipped_model_loads_for_the_object_its_name_and_config_say(name):
    from estimator.model.network import TwoViewEstimator

    match = NAME.match(Path(name).name)
    assert match, (
        f"{name}: expected <estimator|estimator-nview|estimator-real|pvnet>"
        "[-realism|-finetune-realism|-finetune-plain3|-lite-finetune]"
        "-<mug|lmo-NAME>.pt"
    )
    candidate_kind = "-realism-" in name or "-finetune-" in name or "-lite-" in name
    assert candidate_kind == name.startswith(f"{CANDIDATES}/"), "realism: candidates only"
    model = TwoViewEstimator.load(CHECKPOINTS / name)
    config = yaml.safe_load((REPO / ENTRIES[name]["config"]).read_text())
    obj = model.object_model
    assert int(obj.obj_id) == int(config["obj_id"])
    if match["lmo"]:
        assert LMO_NAMES.get(int(obj.obj_id)) == match["lmo"] == obj.name
    else:
        assert obj.name == "mug"
    pvnet = (config.get("estimator") or {}).get("objective") == "pvnet"
    assert pvnet == Path(name).name.startswith("pvnet-")
    assert (model.config.objective == "pvnet") == pvnet


@pytest.mark.parametrize("name", [m for m in MODELS if "-lmo-" in m])
def test_lmo_models_store_the_real_mesh_they_were_trained_on(name, lmo_dir):
    from estimator.model.network import TwoViewEstimator

    stored = TwoViewEstimator.load(CHECKPOINTS / name).object_model
    real = ObjectModel.from_bop(lmo_dir / "models", int(stored.obj_id))
    assert same_object(stored, real), f"{name}: keypoints or diameter differ from the LM-O mesh"


REAL = sorted(n for n in MODELS if Path(n).name.startswith("estimator-real-"))


def test_the_real_frame_models_cover_the_eight_lmo_objects():
    assert sorted(n.removeprefix("estimator-real-lmo-").removesuffix(".pt") for n in REAL) == (
        sorted(LMO_NAMES.values())
    )


@pytest.mark.parametrize("name", REAL)
def test_each_real_frame_model_is_its_candidate_with_the_settings_for_real_frames(name):
    """The real-pair and render figures were measured on the candidates with these settings;
    the shipped file has the candidate's weights and runs with them unless told otherwise."""
    from estimator.model.network import TwoViewEstimator

    candidate = ENTRIES[name].get("candidate", "")
    key = candidate.removeprefix("checkpoints/")
    assert key.startswith(f"{CANDIDATES}/") and key in ENTRIES, (
        f"{name}: no candidate {candidate!r}"
    )
    shipped = TwoViewEstimator.load(CHECKPOINTS / name)
    measured = TwoViewEstimator.load(CHECKPOINTS / key)
    a, b = shipped.state_dict(), measured.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    settings = {k: v for k, v in shipped.run_settings().items() if k != "precision"}
    assert settings == {
        "localisation": "two-view-components",
        "localisation_scale": (1.0, 2.0, 3.0),
        "depth_hypotheses": (0.5, 0.7, 1.0, 1.4, 2.0),
    }
    assert ENTRIES[name]["run_settings"] == {
        k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()
    }
