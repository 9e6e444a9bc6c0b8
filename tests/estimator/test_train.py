import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.data import AugmentConfig
from estimator.model import TwoViewEstimator
from estimator.training import TrainConfig, load_config, lr_factor, train
from estimator.training.checkpoints import atomic_torch_save, capture_rng_state, restore_rng_state
from tests.estimator.tiny_bop import OBJ_ID, make_tiny_bop
from tests.scripts import load_script

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    return make_tiny_bop(tmp_path_factory.mktemp("tinybop"), n_train=3, n_test=1, n_views=4)


def _tiny_cfg(root, out, **kw):
    d = dict(
        data=(str(root / "train"),),
        obj_id=OBJ_ID,
        preset="tiny",
        steps=2,
        batch_size=1,
        val_every=2,
        ckpt_every=1,
        val_scenes=1,
        val_max_pairs=1,
        warmup_steps=1,
        out_dir=str(out),
        progress=False,
        threads=1,
    )
    d.update(kw)
    return TrainConfig(**d)


def test_yaml_config_round_trip_and_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("data: [a/train]\nobj_id: 8\nsteps: 7\nestimator: {coarse_spacing: 0.03}\n")
    cfg = load_config(p, {"lr": 0.01})
    assert cfg.data == ("a/train",) and cfg.steps == 7 and cfg.lr == 0.01
    assert cfg.estimator == {"coarse_spacing": 0.03}
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    p.write_text("steps: 3\nlearning_rate: 1\nbogus: 2\n")
    with pytest.raises(ValueError, match=r"\['bogus', 'learning_rate'\]"):
        load_config(p)
    with pytest.raises(ValueError, match="unknown EstimatorConfig fields"):
        TrainConfig(estimator={"not_a_field": 1})
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(batch_size=0)


def test_lr_schedule_warmup_then_cosine():
    assert lr_factor(0, 10, 110, 0.1) == pytest.approx(0.1)
    assert lr_factor(9, 10, 110, 0.1) == pytest.approx(1.0)
    assert lr_factor(10, 10, 110, 0.1) == pytest.approx(1.0)
    assert lr_factor(60, 10, 110, 0.1) == pytest.approx(0.1 + 0.9 * 0.5)  # half way: cos = 0
    assert lr_factor(110, 10, 110, 0.1) == pytest.approx(0.1)


def test_rng_state_survives_weights_only_round_trip(tmp_path):
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    state = capture_rng_state()
    atomic_torch_save({"rng": state}, tmp_path / "r.pt")
    expect = (random.random(), np.random.rand(), torch.rand(()).item())
    loaded = torch.load(tmp_path / "r.pt", weights_only=True)["rng"]
    restore_rng_state(loaded)
    assert (random.random(), np.random.rand(), torch.rand(()).item()) == expect


def test_atomic_save_keeps_old_file_when_save_fails(tmp_path):
    p = tmp_path / "x.pt"
    atomic_torch_save({"a": torch.ones(2)}, p)
    with pytest.raises((pickle.PicklingError, AttributeError)):  # unpicklable
        atomic_torch_save({"a": lambda: 0}, p)  # lambdas cannot be pickled
    assert torch.equal(torch.load(p, weights_only=True)["a"], torch.ones(2))
    assert [q.name for q in tmp_path.iterdir()] == ["x.pt"]


def test_train_checkpoints_export_and_resume_checks(tiny_root, tmp_path):
    out = tmp_path / "run"
    cfg = _tiny_cfg(tiny_root, out)
    res = train(cfg)
    assert (res.start_step, res.final_step) == (0, 2)
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["step"] == 2
    assert set(ckpt) >= {
        "model",
        "optimizer",
        "scheduler",
        "rng",
        "train_config",
        "estimator_config",
        "best_metric",
    }
    assert ckpt["train_config"]["obj_id"] == OBJ_ID
    assert ckpt["scheduler"]["last_epoch"] == 2
    assert (out / "best.pt").is_file()
    # last.pt carries the best validation's tie-breaker, so a resume keeps breaking ties by it
    kept = torch.load(out / "best.pt", weights_only=True)["best_mean_add"]
    assert ckpt["best_mean_add"] == kept and ckpt["best_step"] == 2
    est = TwoViewEstimator.load(out / "estimator.pt")
    assert est.object_model.obj_id == OBJ_ID
    assert (out / "estimator.pt").stat().st_size < (out / "last.pt").stat().st_size
    assert list((out / "tb").iterdir())
    with pytest.raises(ValueError, match="resume"):
        train(cfg)  # last.pt exists: refuse to overwrite without resume
    with pytest.raises(ValueError, match=r"lr: saved 0.001 vs now 0.002"):
        train(_tiny_cfg(tiny_root, out, lr=0.002), resume=True)
    with pytest.raises(ValueError, match=r"estimator.head_hidden"):
        train(_tiny_cfg(tiny_root, out, estimator={"head_hidden": 4}), resume=True)
    again = train(cfg, resume=True)  # already finished: nothing to do, nothing lost
    assert (again.start_step, again.final_step) == (2, 2)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    curves = EventAccumulator(str(out / "tb"))
    curves.Reload()  # the validation at last.pt's step outlives the resume's purge
    assert [e.step for e in curves.Scalars("val/add_accuracy")] == [2]


def _cli(cfg_path, out, *extra):
    return [
        sys.executable,
        str(REPO / "scripts" / "train_estimator.py"),
        "--config",
        str(cfg_path),
        f"out_dir={out}",
        *extra,
    ]


def _write_cfg(path, root, **kw):
    cfg = _tiny_cfg(root, "unused", **kw).to_dict()
    import yaml

    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.slow
def test_sigkill_at_random_step_then_resume_finishes(tiny_root, tmp_path):
    out = tmp_path / "killed"
    # enough steps that the kill lands mid-run even with fast (bf16) tiny steps
    steps = 40
    cfg_path = _write_cfg(tmp_path / "c.yaml", tiny_root, steps=steps, ckpt_every=2, val_every=20)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        _cli(cfg_path, out), env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    deadline = time.time() + 300
    while not (out / "last.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(random.uniform(0.0, 1.5))  # somewhere in the next steps, maybe mid-write
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = torch.load(out / "last.pt", weights_only=True)["step"]  # never torn
    assert 1 <= saved < steps
    r = subprocess.run(
        _cli(cfg_path, out, "--resume"),
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"start_step={saved} final_step={steps}" in r.stdout
    assert torch.load(out / "last.pt", weights_only=True)["step"] == steps
    assert not list(out.glob(".*.tmp"))
    TwoViewEstimator.load(out / "estimator.pt")


def test_torchrun_two_cpu_processes(tiny_root, tmp_path):
    out = tmp_path / "ddp"
    cfg_path = _write_cfg(tmp_path / "c.yaml", tiny_root, steps=3, ckpt_every=3, val_every=3)
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent))
    assert torchrun is not None
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    cmd = [
        torchrun,
        "--standalone",
        "--nproc_per_node=2",
        str(REPO / "scripts" / "train_estimator.py"),
        "--config",
        str(cfg_path),
        f"out_dir={out}",
        "device=cpu",
    ]
    r = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert r.stdout.count("final_step=3") == 1  # only rank 0 reports
    ckpt = torch.load(out / "last.pt", weights_only=True)
    assert ckpt["step"] == 3
    assert not any(k.startswith("module.") for k in ckpt["model"])
    TwoViewEstimator.load(out / "estimator.pt")


def test_pvnet_objective_trains_the_feature_network_alone(tiny_root, tmp_path):
    """The baselines' own network ("pvnet"): no 3D heads, PVNet's loss only, validated by
    voting + PnP, exported like the estimator; it refuses to estimate a pose itself."""
    from estimator.baselines import MonocularBaseline
    from estimator.model import EstimatorConfig

    cfg = _tiny_cfg(
        tiny_root, tmp_path / "pvnet", estimator={"objective": "pvnet"}, geometric_augment={}
    )
    res = train(cfg)
    assert res.final_step == 2 and res.last_val is not None and res.last_val.num_pairs == 1
    assert 0.0 <= res.last_val.accuracy <= 1.0
    losses = res.last_val.losses
    assert losses["pose_coarse"] == losses["kl_fine"] == 0.0 and losses["vertex"] > 0
    model = TwoViewEstimator.load(tmp_path / "pvnet" / "estimator.pt")
    assert model.config.objective == "pvnet"
    assert model.coarse_head is None and model.fine_head is None
    joint = TwoViewEstimator(EstimatorConfig.preset("tiny"), model.object_model)
    n_joint = sum(p.numel() for p in joint.parameters())
    assert sum(p.numel() for p in model.parameters()) < n_joint
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    K = np.array([[70.0, 0, 39.5], [0, 70.0, 29.5], [0, 0, 1]])
    T = np.eye(4)
    T[0, 3] = 0.1
    with pytest.raises(ValueError, match="no pose head"):
        model.predict(img, img, K, T)
    est = MonocularBaseline(model).predict(img, img, K, T)  # the baseline wraps it
    assert est.found in (True, False) and np.isfinite(est.T_ref_obj).all()


def test_ablation_rows_are_valid_configs_that_differ_by_their_change():
    """Every row of scripts/ablate_training.py is the shipped config plus its change only."""
    import json as _json

    ablate = load_script("ablate_training")
    rows = ablate.rows(
        str(REPO / "configs" / "centre_error_mug_val.json"), ["w=geometric+registration"]
    )
    base = load_config(REPO / "configs" / "estimator_fast.yaml")
    args = type("A", (), {"config": str(REPO / "configs" / "estimator_fast.yaml"), "steps": 10,
                          "runs": "/nonexistent/runs", "results": "/nonexistent/res",
                          "data": ["x"]})()  # fmt: skip
    cfgs = {}
    for name, overrides in rows.items():
        train_cmd = ablate._job(name, overrides, args)[0]
        kv = dict(a.split("=", 1) for a in train_cmd[train_cmd.index(args.config) + 1 :])
        cfgs[name] = load_config(args.config, {k: _json.loads(v) for k, v in kv.items()})
    b = cfgs["baseline"]
    assert b.estimator == base.estimator and b.steps == 10 and b.geometric_augment is None
    assert cfgs["kl_paper"].estimator["kl_direction"] == "paper"
    assert cfgs["registration"].estimator["feature_registration"] == "strided"
    assert cfgs["geometric"].geometric() is not None and cfgs["geometric"].estimator == b.estimator
    assert len(cfgs["centres_measured"].roi_jitter().samples) > 50
    a = cfgs["all"]
    assert a.estimator["fine_center_grad"] and a.geometric_augment == {} and a.roi_jitter_samples
    assert cfgs["kl_paper_beta3"].estimator["beta3"] == 0.02 and "beta3" not in a.estimator
    w = cfgs["w"]
    assert w.geometric_augment == {} and w.estimator["feature_registration"] == "strided"
    assert "kl_direction" not in w.estimator


def test_a_checkpoint_from_before_new_fields_still_resumes():
    """A ``last.pt`` whose configs lack fields added later resumes when the run keeps their
    old values, and still refuses a real change."""
    from estimator.model import EstimatorConfig
    from estimator.training.checkpoints import CKPT_FORMAT, check_resume_compatible

    cfg = TrainConfig(data=("a",), steps=5)
    est = EstimatorConfig.preset("fast")
    train_d, est_d = cfg.to_dict(), est.to_dict()
    for k in ("roi_jitter_samples", "geometric_augment"):
        train_d.pop(k)
    for k in ("feature_registration", "fine_center_grad", "objective"):
        est_d.pop(k)
    old = {"format": CKPT_FORMAT, "train_config": train_d, "estimator_config": est_d}
    check_resume_compatible(old, cfg, est)  # the same run: no error
    with pytest.raises(ValueError, match="feature_registration"):
        check_resume_compatible(
            old, cfg, EstimatorConfig.preset("fast", feature_registration="strided")
        )
    with pytest.raises(ValueError, match="geometric_augment"):
        check_resume_compatible(old, TrainConfig(data=("a",), steps=5, geometric_augment={}), est)


def _estimator_configs() -> list[Path]:
    import yaml

    paths = sorted((REPO / "configs").glob("*.yaml"))
    return [p for p in paths if "obj_id" in (yaml.safe_load(p.read_text()) or {})]


@pytest.mark.parametrize("path", _estimator_configs(), ids=lambda p: p.name)
def test_committed_training_configs_load_and_warm_up_briefly(path):
    """Every committed estimator config loads, and its warm-up is a short start of the run,
    not the run itself (a copy-paste once set warmup_steps = steps in the PVNet configs)."""
    cfg = load_config(path)
    assert cfg.warmup_steps <= cfg.steps // 10, (cfg.warmup_steps, cfg.steps)
    for d in (*cfg.data, *cfg.val_data):
        assert d.startswith("data/"), d


def test_augment_config_reaches_the_training_data(tmp_path):
    cfg = load_config(
        REPO / "configs" / "estimator_fast.yaml", {"augment_config": {"jpeg_prob": 0.5}}
    )
    assert cfg.photometric().jpeg_prob == 0.5 and cfg.photometric().brightness == 0.3
    assert load_config(REPO / "configs" / "estimator_fast.yaml").photometric() == AugmentConfig()
    with pytest.raises(ValueError, match="augment_config: unknown fields"):
        load_config(REPO / "configs" / "estimator_fast.yaml", {"augment_config": {"jpg": 1}})


def test_checkpoint_selection_breaks_accuracy_ties_by_mean_add():
    """A run still at 0 % (e.g. an early PVNet) keeps its improving checkpoint, not its first."""
    from estimator.training.loop import is_better

    assert is_better(0.0, 0.05, 0.0, 0.09) and not is_better(0.0, 0.09, 0.0, 0.05)
    assert is_better(0.2, 0.9, 0.1, 0.01) and not is_better(0.1, 0.01, 0.2, 0.9)
    assert is_better(0.0, 0.3, -1.0, float("inf"))  # the first validation
    assert not is_better(float("nan"), 0.1, -1.0, float("inf"))


def test_validation_mean_add_is_over_the_pairs_with_a_pose():
    """A pair without a pose (inf) must not turn the tie-breaking mean into inf or NaN."""
    from estimator.training.loop import is_better
    from estimator.training.validation import mean_found

    assert mean_found(np.array([0.02, np.inf, 0.04])) == pytest.approx(0.03)
    assert mean_found(np.array([np.inf, np.inf])) == float("inf")
    assert mean_found(np.array([0.01])) == pytest.approx(0.01)
    # two runs at 0 % that both miss pairs: the one closer on the rest is kept
    near, far = mean_found(np.array([0.05, np.inf])), mean_found(np.array([0.09, np.inf]))
    assert is_better(0.0, near, 0.0, far) and not is_better(0.0, far, 0.0, near)
    # a checkpoint that kept NaN (written before mean_found) or nothing resumes without a tie
    from estimator.training.loop import kept_mean_add

    assert kept_mean_add({"best_mean_add": float("nan")}) == float("inf")
    assert kept_mean_add({}) == float("inf") and kept_mean_add({"best_mean_add": 0.2}) == 0.2
    assert is_better(0.0, near, 0.0, kept_mean_add({"best_mean_add": float("nan")}))


def test_a_config_extends_its_base_nested_fields_key_by_key(tmp_path):
    """``base:`` (relative to the file) is read first; the file's keys replace it, nested
    mappings key by key; command-line overrides still replace whole fields."""
    from estimator.training.config import read_config_mapping

    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "root.yaml").write_text(
        "steps: 9\nlr: 0.01\n"
        "estimator: {coarse_spacing: 0.03, feature_encoder: efficientnet_lite0}\n"
    )
    (tmp_path / "base" / "mid.yaml").write_text("base: root.yaml\nlr: 0.02\n")
    child = tmp_path / "child.yaml"
    child.write_text(
        "base: base/mid.yaml\ndata: [a/train]\nobj_id: 5\nestimator: {coarse_spacing: 0.02}\n"
    )
    d = read_config_mapping(child)
    assert "base" not in d and d["steps"] == 9 and d["lr"] == 0.02 and d["obj_id"] == 5
    assert d["estimator"] == {"coarse_spacing": 0.02, "feature_encoder": "efficientnet_lite0"}
    cfg = load_config(child, {"estimator": {"head_hidden": 8}})
    assert cfg.estimator == {"head_hidden": 8} and cfg.steps == 9 and cfg.data == ("a/train",)


def test_a_bad_base_is_refused_by_name(tmp_path):
    from estimator.training.config import read_config_mapping

    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("base: b.yaml\nsteps: 3\n")
    b.write_text("base: a.yaml\n")
    with pytest.raises(ValueError, match=r"base: a cycle of configs"):
        read_config_mapping(a)
    a.write_text("base: nowhere.yaml\n")
    with pytest.raises(ValueError, match=r"a.yaml: base: no such config file .*nowhere.yaml"):
        read_config_mapping(a)
    a.write_text("base: [b.yaml]\n")
    with pytest.raises(ValueError, match=r"base: expected a config file's path, got \['b.yaml'\]"):
        read_config_mapping(a)
    b.write_text("- 1\n")
    a.write_text("base: b.yaml\n")
    with pytest.raises(ValueError, match=r"b.yaml: expected a mapping"):
        read_config_mapping(a)


def test_the_realism_configs_differ_from_their_base_only_in_data_object_and_run():
    """The per-object realism configs hold only what is theirs; the recipe lives in one file."""
    import yaml

    paths = sorted((REPO / "configs").glob("*_realism_lmo_*.yaml"))
    assert len(paths) == 3 * 8, [p.name for p in paths]  # estimator, PVNet, fine-tuning
    for p in paths:
        own = yaml.safe_load(p.read_text())
        fine_tune = p.name.startswith("estimator_finetune_")
        extra = {"init_from"} if fine_tune else set()
        assert set(own) == {"base", "data", "val_data", "obj_id", "out_dir"} | extra, p.name
        cfg = load_config(p)
        assert cfg.steps == 3000 and cfg.augment_config["jpeg_prob"] == 0.3, p.name


def test_the_fine_tuning_configs_start_from_the_shipped_model_on_both_renders():
    """Realism fine-tuning starts from the object's shipped model and keeps its plain renders in
    the mix (and in validation), so what the shipped model does on them is not trained away."""
    configs = sorted((REPO / "configs").glob("estimator_finetune_*_lmo_*.yaml"))
    assert len(configs) == 8 + 1, [p.name for p in configs]  # eight, and the eggbox's 3:1
    for p in configs:
        name = p.stem.split("_lmo_")[1]
        cfg = load_config(p)
        assert cfg.init_from == f"checkpoints/estimator-lmo-{name}.pt", p.name
        assert (REPO / cfg.init_from).is_file(), cfg.init_from
        plain, realism = f"data/lmo-{name}-wild/", f"data/lmo-{name}-wild-realism/"
        for splits in (cfg.data, cfg.val_data):
            assert any(d.startswith(plain) for d in splits), (p.name, splits)
            assert any(d.startswith(realism) for d in splits), (p.name, splits)
        assert cfg.estimator.get("feature_encoder", "resnet") == "resnet", p.name
        n_plain = sum(d.startswith(plain) for d in cfg.data)
        n_realism = sum(d.startswith(realism) for d in cfg.data)
        ratio = 3 if "_plain3_" in p.name else 1  # plain pairs drawn to each realism pair
        assert n_plain == ratio * n_realism, (p.name, cfg.data)
        assert len(set(cfg.data)) == 4 and len(cfg.val_data) == 2, p.name


def test_the_lite_fine_tuning_configs_start_from_the_realism_candidates_on_both_renders():
    """The Lite0 realism candidates fine-tuned on plain + realism renders keep their encoder and
    start from the candidate file that was measured."""
    import yaml

    configs = sorted((REPO / "configs").glob("estimator_lite_finetune_lmo_*.yaml"))
    assert configs
    for p in configs:
        name = p.stem.removeprefix("estimator_lite_finetune_lmo_")
        own = yaml.safe_load(p.read_text())
        assert set(own) == {"base", "data", "val_data", "obj_id", "init_from", "out_dir"}, p.name
        cfg = load_config(p)
        assert cfg.init_from == f"checkpoints/candidates/estimator-realism-lmo-{name}.pt", p.name
        assert (REPO / cfg.init_from).is_file(), cfg.init_from
        assert cfg.estimator["feature_encoder"] == "efficientnet_lite0", p.name
        plain, realism = f"data/lmo-{name}-wild/", f"data/lmo-{name}-wild-realism/"
        assert sum(d.startswith(plain) for d in cfg.data) == 2, p.name
        assert sum(d.startswith(realism) for d in cfg.data) == 2, p.name
        assert {d.split("/")[1] for d in cfg.val_data} == {f"lmo-{name}-wild",
                                                          f"lmo-{name}-wild-realism"}  # fmt: skip
        assert cfg.steps == 2000 and cfg.warmup_steps == 50, p.name
