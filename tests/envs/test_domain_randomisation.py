"""Domain randomisation of the tabletop (issue 16): textures, backdrop, lights, BOP distractors."""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from envs.camera import look_at
from envs.scene import SceneConfig, TabletopScene
from envs.scene_config import load_scene_config
from envs.scene_spec import WALL_DISTANCE_M, bop_distractors
from envs.textures import TEXTURE_KINDS, random_texture
from tests.scripts import load_script

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("kind", TEXTURE_KINDS)
def test_every_texture_kind_is_seeded_and_varied(kind):
    a = random_texture(np.random.default_rng(3), 64, [kind])
    b = random_texture(np.random.default_rng(3), 64, [kind])
    c = random_texture(np.random.default_rng(4), 64, [kind])
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 2.0  # another seed, another texture
    assert a.std() > 0.5 or kind == "photo"  # not a flat colour


def test_random_texture_refuses_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="size"):
        random_texture(rng, 8)
    with pytest.raises(ValueError, match="kinds"):
        random_texture(rng, 64, ["marble"])


def _tiny_bop_models(root: Path) -> Path:
    """A BOP models folder with two coloured boxes (ids 3 and 7, millimetres)."""
    models = root / "models"
    models.mkdir(parents=True)
    info = {}
    for obj_id, colour in ((3, (200, 30, 30, 255)), (7, (30, 30, 200, 255))):
        box = trimesh.creation.box((40.0, 50.0, 60.0))
        box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=np.tile(colour, (8, 1)))
        box.export(models / f"obj_{obj_id:06d}.ply")
        info[str(obj_id)] = {"diameter": float(np.linalg.norm([40, 50, 60]))}
    (models / "models_info.json").write_text(json.dumps(info))
    return models


def _realism(models_dir: Path | None = None, **kw) -> SceneConfig:
    return SceneConfig(
        width=96, height=72, random_textures=True, texture_size=32, backdrop=True,
        extra_lights=(1, 3), light_colour=0.3,
        distractor_models_dir=None if models_dir is None else str(models_dir), **kw,
    )  # fmt: skip


def test_realistic_scene_is_reproducible_and_varies_with_the_seed(tmp_path):
    models = _tiny_bop_models(tmp_path)
    with TabletopScene("mug", _realism(models, min_distractors=8, max_distractors=20)) as scene:
        assert {"bop_3", "bop_7"} <= set(scene.pool_names)
        m = scene.model
        cam = look_at(np.array([0.4, -0.5, 0.45]), np.zeros(3))
        images, tables = [], []
        for seed in (5, 5, 6):
            scene.reset(seed)
            images.append(scene.render_rgb(cam).copy())
            tid = scene._random_tex[0]
            tables.append(m.tex_data[m.tex_adr[tid] : m.tex_adr[tid] + 32 * 32 * 3].copy())
            on = int(m.light_active[scene._extra_light_ids].sum())
            assert 1 <= on <= 3
            walls = np.linalg.norm(m.geom_pos[scene._wall_gids][:, :2], axis=1)
            assert np.all((walls >= WALL_DISTANCE_M[0]) & (walls <= WALL_DISTANCE_M[1]))
            for name in ("bop_3", "bop_7"):  # their own colours: the default (material) rgba
                body = scene._pool[scene.pool_names.index(name)]
                np.testing.assert_allclose(m.geom_rgba[body.visual_geoms], [[0.5, 0.5, 0.5, 1]])
        np.testing.assert_array_equal(images[0], images[1])
        np.testing.assert_array_equal(tables[0], tables[1])
        assert np.abs(tables[0].astype(int) - tables[2]).mean() > 2.0
        assert np.abs(images[0].astype(int) - images[2]).mean() > 2.0


def test_bop_distractors_leave_out_the_target_and_check_the_folder(tmp_path):
    models = _tiny_bop_models(tmp_path)
    assert [o.obj_id for o in bop_distractors(str(models), 3)] == [7]
    assert [o.obj_id for o in bop_distractors(str(models), 0)] == [3, 7]
    assert bop_distractors(None, 3) == []
    with pytest.raises(FileNotFoundError, match="distractor_models_dir"):
        bop_distractors(str(tmp_path / "nowhere"), 3)


def test_texture_upload_reaches_the_renderer():
    """A re-drawn table texture changes the rendered table (mjr_uploadTexture), not only the
    model's copy of it."""
    cfg = SceneConfig(width=96, height=72, random_textures=True, texture_size=32)
    with TabletopScene("mug", cfg) as scene:
        cam = look_at(np.array([0.0, -0.05, 0.6]), np.zeros(3))  # looking down at the table
        scene.reset(1)
        before = scene.render_rgb(cam).astype(int)
        m, tid = scene.model, scene._random_tex[0]
        adr = m.tex_adr[tid]
        m.tex_data[adr : adr + 32 * 32 * 3] = 255 - m.tex_data[adr : adr + 32 * 32 * 3]
        mujoco.mjr_uploadTexture(m, scene._renderer._mjr_context, tid)
        after = scene.render_rgb(cam).astype(int)
        assert np.abs(before - after).mean() > 10.0


def test_textures_reach_their_own_scene_when_a_process_holds_two():
    """A reset uploads its textures into its own renderer's OpenGL context: another scene
    created later (its context current) must not receive them."""
    cfg = SceneConfig(width=64, height=48, random_textures=True, texture_size=32)
    cam = look_at(np.array([0.0, -0.05, 0.6]), np.zeros(3))
    with TabletopScene("mug", cfg) as fresh:
        fresh.reset(7)
        want = fresh.render_rgb(cam).astype(int)
    with TabletopScene("mug", cfg) as a, TabletopScene("mug", cfg) as b:
        b.reset(2)
        b.render_rgb(cam)
        a.reset(7)  # b's context is the current one here
        got = a.render_rgb(cam).astype(int)
    assert np.abs(got - want).mean() < 0.5


def test_settings_are_checked():
    with pytest.raises(ValueError, match="extra_lights"):
        SceneConfig(extra_lights=(3, 1))
    with pytest.raises(ValueError, match="extra_lights"):
        SceneConfig(extra_lights=(0, 7))  # MuJoCo draws 8 lights; key and fill take 2
    with pytest.raises(ValueError, match="texture_size"):
        SceneConfig(texture_size=64.0)
    with pytest.raises(ValueError, match="light_colour"):
        SceneConfig(light_colour=1.5)
    with pytest.raises(ValueError, match="texture_size"):
        SceneConfig(texture_size=4)


def test_the_realism_config_loads_and_unknown_fields_are_named(tmp_path):
    cfg = load_scene_config(REPO / "configs" / "scene_realism.yaml", width=64)
    assert cfg.width == 64 and cfg.random_textures and cfg.backdrop and cfg.object_texture
    assert cfg.extra_lights == (0, 3) and cfg.light_diffuse == (0.35, 1.0)
    bad = tmp_path / "bad.yaml"
    bad.write_text("random_texture: true\n")
    with pytest.raises(ValueError, match="random_texture"):
        load_scene_config(bad)


def _ablate_realism():
    """scripts/ablate_realism.py as a module."""
    return load_script("ablate_realism")


def test_realism_ablation_rows_are_valid_scene_and_training_configs(tmp_path):
    """Every row of scripts/ablate_realism.py renders with a valid SceneConfig and trains
    with a valid TrainConfig on its own renders (the plain rows on the plain data)."""
    import dataclasses
    import json as _json
    import types

    from estimator.training import load_config

    ablr = _ablate_realism()
    rows = ablr.rows(str(REPO / "configs" / "scene_realism.yaml"))
    assert list(rows) == ["plain", "texture", "surfaces", "lights", "clutter", "sensor", "all"]
    cfg_path = str(REPO / "configs" / "estimator_fast_lmo_ape.yaml")
    args = types.SimpleNamespace(
        config=cfg_path, plain_data="data/lmo-ape-wild", data=str(tmp_path / "d"),
        runs=str(tmp_path / "r"), results=str(tmp_path / "res"), steps=10, object="lmo:1",
        real="../shared/data/lmo/real_dev",
    )  # fmt: skip
    plain = SceneConfig()
    for name, (scene, train) in rows.items():
        cmds = ablr._job(name, scene, train, args)
        renders = [c for c in cmds if "scripts/render_wild.py" in c]
        assert len(renders) == (1 if scene else 0), name
        if scene:
            sc = load_scene_config(renders[0][renders[0].index("--scene-config") + 1])
            changed = {f.name for f in dataclasses.fields(SceneConfig)
                       if getattr(sc, f.name) != getattr(plain, f.name)}  # fmt: skip
            assert changed and changed <= set(scene), (name, changed)
        train_cmd = next(c for c in cmds if "scripts/train_estimator.py" in c)
        kv = dict(a.split("=", 1) for a in train_cmd[train_cmd.index(cfg_path) + 1 :])
        tc = load_config(cfg_path, {k: _json.loads(v) for k, v in kv.items()})
        assert tc.steps == 10 and tc.data[0].startswith(
            args.plain_data if not scene else str(tmp_path / "d" / name)
        )
        assert (tc.photometric().jpeg_prob > 0) == (name in ("sensor", "all"))
        loc = next(c for c in cmds if "scripts/evaluate_real_dev.py" in c)  # after the training
        assert cmds.index(loc) > cmds.index(train_cmd)
        assert loc[loc.index("--estimator") + 1] == str(tmp_path / "r" / name / "estimator.pt")
        assert loc[loc.index("--json") + 1].startswith(str(tmp_path / "res" / name))


def test_realism_ablation_dry_run_prints_the_commands_and_writes_nothing(tmp_path, capsys):
    ablr = _ablate_realism()
    out = tmp_path / "out"
    ablr.main(["--rows", "texture", "sensor", "--dry-run", "--data", str(out / "d"),
               "--runs", str(out / "r"), "--results", str(out / "res")])  # fmt: skip
    printed = capsys.readouterr().out
    assert "# texture" in printed and "# sensor" in printed
    assert f"--scene-config {out / 'res' / 'texture' / 'scene.yaml'}" in printed
    assert not out.exists()


def test_realism_ablation_checkpoint_row_is_only_evaluated(tmp_path, capsys):
    """--checkpoint-row NAME=PATH scores a trained estimator beside the rows: no render, no
    training, the given file in both evaluations; a malformed or clashing row is refused."""
    ablr = _ablate_realism()
    ckpt = tmp_path / "shipped.pt"
    ckpt.write_bytes(b"")
    out = tmp_path / "out"
    base = ["--rows", "plain", "--dry-run", "--runs", str(out / "r"), "--results", str(out / "res")]
    ablr.main([*base, "--checkpoint-row", f"shipped={ckpt}"])
    printed = capsys.readouterr().out
    block = printed[printed.index("# shipped") :]
    assert "render_wild.py" not in block and "train_estimator.py" not in block
    assert f"--checkpoint {ckpt}" in block and f"--estimator {ckpt}" in block
    assert f"--json {out / 'res' / 'shipped'}" in block
    for bad, match in (("shipped", "NAME=PATH"), (f"plain={ckpt}", "already a row"),
                       (f"x={tmp_path / 'missing.pt'}", "not a file")):  # fmt: skip
        with pytest.raises(SystemExit, match=match):
            ablr.main([*base, "--checkpoint-row", bad])


def test_render_wild_passes_the_camera_distance_to_every_split():
    rw = load_script("render_wild")
    cmds = rw.commands("lmo:11", "data/x", ("train", "val"), distance=(0.5, 1.5))
    for cmd in cmds:
        i = cmd.index("--distance")
        assert cmd[i + 1 : i + 3] == ["0.5", "1.5"]
    assert all("--distance" not in c for c in rw.commands("lmo:11", "data/x", ("train",)))
    for bad in [(1.5, 0.5), (0.5, float("inf")), (float("nan"), 1.0), (0.0, 1.0)]:
        with pytest.raises(ValueError, match="^distance: expected"):
            rw.commands("lmo:11", "data/x", ("train",), distance=bad)
    with pytest.raises(SystemExit):
        rw.main(["--object", "lmo:11", "--out", "data/x", "--distance", "0", "1"])


def test_render_wild_passes_the_image_fraction_to_every_split():
    rw = load_script("render_wild")
    cmds = rw.commands("lmo:10", "data/x", ("train", "val"), image_fraction=1.0)
    for cmd in cmds:
        assert cmd[cmd.index("--image-fraction") + 1] == "1.0"
    assert all("--image-fraction" not in c for c in rw.commands("lmo:10", "data/x", ("train",)))
    with pytest.raises(ValueError, match="image-fraction"):
        rw.commands("lmo:10", "data/x", ("train",), image_fraction=1.5)
    with pytest.raises(SystemExit):
        rw.main(["--object", "lmo:10", "--out", "data/x", "--image-fraction", "-0.1"])
