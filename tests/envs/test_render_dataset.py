"""render_dataset: GT that matches the written masks, resumable writing, baseline settings."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from envs.dataset import render_dataset
from envs.scene import SceneConfig
from envs.viewpoints import ViewpointConfig
from estimator import bop
from estimator.data import PairDataset
from estimator.geometry import project, transform_points
from estimator.objects import ObjectModel

pytestmark = pytest.mark.filterwarnings("ignore:depth beyond")


def _snapshot(root):
    return {
        str(p.relative_to(root)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    kwargs = dict(
        out_dir=root, object_name="mug", num_scenes=2, views_per_scene=3,
        scene_config=SceneConfig(width=64, height=48), progress=False,
    )  # fmt: skip
    stats = render_dataset(**kwargs)
    return root, kwargs, stats


def test_layout_and_stats(dataset):
    root, _, stats = dataset
    assert stats.scenes_rendered == 2 and stats.views_rendered == 6
    for scene_id in (0, 1):
        assert bop.is_scene_complete(root / "train", scene_id)
    assert (root / "models" / "models_info.json").is_file()
    assert (root / "models" / "obj_000008.ply").is_file()  # mug: 1 + index in the names
    assert (root / "camera.json").is_file()
    assert 0.0 < stats.baseline_min_m <= stats.baseline_mean_m <= stats.baseline_max_m < 1.0


def test_projected_model_points_land_in_masks(dataset):
    root, _, _ = dataset
    obj = ObjectModel.from_bop(root / "models", 8)
    for scene_dir in bop.list_scene_dirs(root / "train"):
        views = bop.read_scene(scene_dir)
        assert len(views) == 3
        for v in views:
            uv, z = project(transform_points(v.T_cam_obj, obj.points), v.K)
            assert np.all(z > 0)
            px = np.round(uv).astype(int)
            inside = (px[:, 0] >= 0) & (px[:, 0] < 64) & (px[:, 1] >= 0) & (px[:, 1] < 48)
            assert inside.mean() > 0.9
            px = px[inside]
            # 1-pixel tolerance at this tiny resolution: dilate the mask by one pixel
            m = v.mask.copy()
            m[1:] |= v.mask[:-1]
            m[:-1] |= v.mask[1:]  # noqa: E702
            m[:, 1:] |= v.mask[:, :-1]
            m[:, :-1] |= v.mask[:, 1:]  # noqa: E702
            assert m[px[:, 1], px[:, 0]].mean() > 0.98
            assert np.all(v.mask_visib <= v.mask)
            assert v.depth is not None and np.all(v.depth[v.mask_visib] > 0)


def test_seeds_and_dataset_loader(dataset):
    root, _, _ = dataset
    ds = PairDataset(root / "train", obj_id=8, image_size=(32, 24))
    assert len(ds) == 4  # 2 scenes x 2 adjacent pairs
    assert 0.0 < float(ds[0].baseline_m) < 1.0
    # scenes differ (seed = base seed + scene id)
    a, b = (bop.read_scene(d)[0] for d in bop.list_scene_dirs(root / "train"))
    assert not np.allclose(a.T_cam_world, b.T_cam_world)


def test_render_info_records_the_seeds(dataset):
    root, kwargs, _ = dataset
    info = json.loads((root / "train" / bop.RENDER_INFO).read_text())
    assert info["base_seed"] == 0 and info["scene_seed"] == "base_seed + scene_id"
    assert info["num_scenes"] == kwargs["num_scenes"] and info["object"] == kwargs["object_name"]
    with pytest.raises(ValueError, match="seed"):
        render_dataset(**{**kwargs, "seed": 5})  # resuming with another seed would mix seeds


def test_second_run_changes_nothing(dataset):
    root, kwargs, _ = dataset
    before = _snapshot(root)
    stats = render_dataset(**kwargs)
    assert stats.scenes_rendered == 0 and stats.views_rendered == 0
    assert _snapshot(root) == before


def test_incomplete_scene_is_rewritten(tmp_path):
    kwargs = dict(
        out_dir=tmp_path, object_name="box", num_scenes=1, views_per_scene=2,
        scene_config=SceneConfig(width=32, height=24, max_distractors=0), progress=False,
        split="test",
    )  # fmt: skip
    render_dataset(**kwargs)
    scene = tmp_path / "test" / "000000"
    first = (scene / "scene_gt.json").read_bytes()
    (scene / ".done").unlink()  # as if killed before the end
    (scene / "rgb" / "000001.png").write_bytes(b"half a file")
    (scene / ".scene_gt.json.123.tmp").write_bytes(b"{")
    stats = render_dataset(**kwargs)
    assert stats.scenes_rendered == 1
    assert (scene / "scene_gt.json").read_bytes() == first  # same seed, same scene
    assert len(bop.read_scene(scene)) == 2
    assert not list(scene.glob(".*.tmp"))


def test_render_info_records_the_viewpoints(dataset):
    root, _, _ = dataset
    info = json.loads((root / "train" / bop.RENDER_INFO).read_text())
    assert info["viewpoints"] == json.loads(json.dumps(dataclasses.asdict(ViewpointConfig())))
    assert "trajectory" not in info


def test_occluded_split_redraws_hidden_views(tmp_path):
    vp = ViewpointConfig(image_fraction=0.0, roll_deg=0.0)
    stats = render_dataset(
        tmp_path, "mug", num_scenes=2, views_per_scene=3, progress=False, split="test_occ",
        scene_config=SceneConfig(width=64, height=48), viewpoints=vp, occluded=True,
    )  # fmt: skip
    assert stats.visib_fract_min >= 0.1 - 1e-9
    info = json.loads((tmp_path / "test_occ" / bop.RENDER_INFO).read_text())
    assert info["viewpoints"]["elevation_deg"] == [10.0, 40.0]
    assert info["viewpoints"]["min_visib_fract"] == pytest.approx(0.1)


def test_target_lookalikes_join_the_distractor_pool():
    from envs.scene import TabletopScene

    cfg = SceneConfig(width=32, height=24, target_lookalikes=2, builtin_distractors=False)
    with TabletopScene("mug", cfg) as scene:
        assert scene.pool_names[-2:] == ["look_0", "look_1"]
    with pytest.raises(ValueError, match="target_lookalikes"):
        SceneConfig(target_lookalikes=-1)
