"""PPO training for baseline selection: config from YAML, callbacks, resume.

SB3 does the learning; this module only builds its pieces. A run folder holds::

    run_dir/config.yaml                  # the config used (rl-zoo style, one env id key)
    run_dir/checkpoints/ppo_<N>_steps.zip  # every checkpoint_freq env steps (atomic writes)
    run_dir/monitor/<rank>.monitor.csv   # training episodes (SB3 Monitor)
    run_dir/eval/evaluations.npz         # EvalCallback results on fixed seeds (atomic)
    run_dir/eval/0.monitor.csv           # evaluation episodes
    run_dir/best_model.zip, final_model.zip
    run_dir/tb/PPO_1/                    # TensorBoard event files

Config files follow the rl-baselines3-zoo layout: the top-level key is the env id, its
mapping holds PPO's keyword arguments plus the run settings of ``PPOConfig``; unknown keys
are a ``ValueError`` that lists them.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecTransposeImage,
    is_vecenv_wrapped,
)

from agents.make_env import EVAL_SEED_OFFSET, load_env_kwargs, make_vec_env
from estimator.io import atomic_write, atomic_write_text

CHECKPOINT_PREFIX = "ppo"
_CHECKPOINT_RE = re.compile(rf"^{CHECKPOINT_PREFIX}_(\d+)_steps\.zip$")


@dataclass(frozen=True)
class PPOConfig:
    """One PPO run: env, PPO hyperparameters (SB3 names) and run settings.

    Tabletop-v0 episodes are one step long, so ``gamma`` and ``gae_lambda`` have no effect
    there (the return is the single reward); they matter for TabletopSequential-v0.
    """

    env_id: str = "StereoPose/Tabletop-v0"
    """Registered env id (the YAML file's top-level key)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gym.make`` (object, estimator, max_baseline, move_cost...)."""
    env_config: str | None = None
    """A YAML file of env settings (``agents.make_env.load_env_kwargs``; e.g. the protocol's
    ``configs/agent_occluded.yaml``, so training and evaluation share one definition of the
    episodes); ``env_kwargs`` win over it."""
    n_envs: int = 2
    """Training envs (SubprocVecEnv workers)."""
    n_timesteps: int = 20_000
    """Total env steps of the run (across all envs; resume continues up to it)."""
    seed: int = 0
    """Seed of PPO and of the training envs (env rank r: seed + r)."""
    policy: str = "MultiInputPolicy"
    """SB3 policy name (Dict observations need MultiInputPolicy)."""
    learning_rate: float | str = 3e-4
    """Adam learning rate: a number (constant) or the RL Zoo's ``"lin_<value>"`` (decaying
    linearly from ``value`` to 0 over the run)."""
    n_steps: int = 128
    """Steps per env per rollout (rollout size n_steps * n_envs)."""
    batch_size: int = 64
    """Minibatch size."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gamma: float = 0.99
    """Discount (no effect with one-step episodes)."""
    gae_lambda: float = 0.95
    """GAE lambda (no effect with one-step episodes)."""
    clip_range: float = 0.2
    """PPO clipping range."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient clipping norm."""
    normalize_advantage: bool = True
    """Normalise advantages per minibatch."""
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    """SB3 ``policy_kwargs`` (a mapping, e.g. ``{net_arch: [64, 64], log_std_init: -0.5}``)."""
    eval_freq: int = 2_000
    """Evaluate every this many env steps (total across envs); 0 disables."""
    n_eval_episodes: int = 50
    """Episodes per evaluation, reset from the same fixed seeds each time."""
    eval_seed: int = EVAL_SEED_OFFSET
    """Seed of the evaluation env (disjoint from the training seeds)."""
    checkpoint_freq: int = 2_000
    """Checkpoint every this many env steps (total across envs)."""
    device: str = "cpu"
    """Torch device of the policy."""
    torch_threads: int = 1
    """``torch.set_num_threads`` in the training process during ``train``. 1 on a 2-core
    machine with 2 env workers: measured NatureCNN update 43 ms/minibatch with 1 thread vs
    208 ms with 2 (oversubscribed), ~2.6x the env steps/s overall."""

    def __post_init__(self) -> None:
        positive = ("n_envs", "n_timesteps", "n_steps", "batch_size", "n_epochs")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name}: expected a positive int, got {value!r}")
        for name in ("eval_freq", "checkpoint_freq", "n_eval_episodes"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name}: expected an int >= 0, got {value!r}")
        learning_rate_value(self.learning_rate)  # a clear error for a bad value
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"env_kwargs: expected a mapping, got {type(self.env_kwargs)}")
        if not isinstance(self.policy_kwargs, dict):
            raise ValueError(f"policy_kwargs: expected a mapping, got {type(self.policy_kwargs)}")
        if not (isinstance(self.torch_threads, int) and self.torch_threads >= 1):
            raise ValueError(f"torch_threads: expected an int >= 1, got {self.torch_threads!r}")

    def env_settings(self) -> dict[str, Any]:
        """The ``gym.make`` keyword arguments: ``env_config``'s, then ``env_kwargs``."""
        return load_env_kwargs(self.env_config, **self.env_kwargs)

    def ppo_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``stable_baselines3.PPO`` (besides env and logging)."""
        names = (
            "learning_rate",
            "n_steps",
            "batch_size",
            "n_epochs",
            "gamma",
            "gae_lambda",
            "clip_range",
            "ent_coef",
            "vf_coef",
            "max_grad_norm",
            "normalize_advantage",
            "seed",
            "device",
        )
        kwargs = {name: getattr(self, name) for name in names}
        kwargs["learning_rate"] = learning_rate_schedule(self.learning_rate)
        kwargs["policy_kwargs"] = dict(self.policy_kwargs)
        return kwargs

    def to_yaml(self) -> str:
        """The config in the rl-zoo layout that ``load_config`` reads back."""
        body = {k: v for k, v in dataclasses.asdict(self).items() if k != "env_id"}
        return yaml.safe_dump({self.env_id: body}, sort_keys=False)


def learning_rate_value(learning_rate: float | str) -> float:
    """The initial learning rate of ``learning_rate`` (a number or ``"lin_<value>"``)."""
    value = learning_rate
    if isinstance(learning_rate, str):
        if not learning_rate.startswith("lin_"):
            raise ValueError(f"learning_rate: expected a number or 'lin_<value>', got "
                             f"{learning_rate!r}")  # fmt: skip
        try:
            value = float(learning_rate[4:])
        except ValueError:
            raise ValueError(
                f"learning_rate: expected 'lin_<number>', got {learning_rate!r}"
            ) from None
    if isinstance(value, bool) or not isinstance(value, float | int) or not value > 0:
        raise ValueError(f"learning_rate: expected > 0, got {learning_rate!r}")
    return float(value)


def learning_rate_schedule(learning_rate: float | str) -> float | Callable[[float], float]:
    """SB3's ``learning_rate``: the number, or for ``"lin_<v>"`` ``progress_remaining * v``."""
    value = learning_rate_value(learning_rate)
    if isinstance(learning_rate, str):
        return LinearSchedule(value, 0.0, 1.0)  # SB3's: value at the start, 0 at the end
    return value


_FIELDS = {f.name for f in dataclasses.fields(PPOConfig)} - {"env_id"}


def config_from_dict(data: dict[str, Any], env_id: str | None = None) -> PPOConfig:
    """Build a ``PPOConfig`` from an rl-zoo style mapping ``{env_id: {key: value}}``.

    Args:
        data: the parsed YAML document.
        env_id: which top-level key to use; None: the only one.

    Returns:
        The config.

    Raises:
        ValueError: the document is not a mapping of env ids to mappings, the env id is
            missing, or a key is unknown (all unknown keys are listed).
    """
    if not isinstance(data, dict) or not data:
        raise ValueError(f"config: expected a mapping {{env_id: {{...}}}}, got {data!r}")
    if env_id is None:
        if len(data) != 1:
            raise ValueError(f"env_id: the config has several env ids {sorted(data)}; pick one")
        env_id = next(iter(data))
    if env_id not in data:
        raise ValueError(f"env_id: expected one of {sorted(data)}, got {env_id!r}")
    body = data[env_id] or {}
    if not isinstance(body, dict):
        raise ValueError(f"config[{env_id!r}]: expected a mapping, got {type(body).__name__}")
    unknown = sorted(set(body) - _FIELDS)
    if unknown:
        raise ValueError(
            f"config[{env_id!r}]: unknown keys {unknown}; expected a subset of {sorted(_FIELDS)}"
        )
    return PPOConfig(env_id=env_id, **body)


def load_config(path: str | os.PathLike[str], env_id: str | None = None) -> PPOConfig:
    """Read an rl-zoo style YAML config (``yaml.safe_load``); see ``config_from_dict``."""
    with open(path) as f:
        data = yaml.safe_load(f)
    return config_from_dict(data, env_id)


def _atomic_save(model: BaseAlgorithm, path: Path) -> Path:
    """``model.save`` to a temp file in the same folder, then rename onto ``path``."""
    return atomic_write(path, model.save)


def save_model(model: BaseAlgorithm, path: str | os.PathLike[str]) -> Path:
    """Save an SB3 model atomically to ``path`` (``.zip`` appended when missing)."""
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_name(path.name + ".zip")
    return _atomic_save(model, path)


class AtomicCheckpointCallback(CheckpointCallback):
    """``CheckpointCallback`` whose zips are written to a temp file and renamed.

    ``save_freq`` counts calls, i.e. steps of the vector env; ``train`` converts from total
    env steps. Names: ``<save_path>/ppo_<num_timesteps>_steps.zip``.
    """

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            path = Path(self._checkpoint_path(extension="zip"))
            _atomic_save(self.model, path)
            if self.verbose >= 2:
                print(f"Saving model checkpoint to {path}")
        return True


class SaveBestCallback(BaseCallback):
    """Used as ``EvalCallback(callback_on_new_best=...)``: saves the model atomically."""

    def __init__(self, path: str | os.PathLike[str], verbose: int = 0) -> None:
        super().__init__(verbose)
        self.path = Path(path)

    def _on_step(self) -> bool:
        save_model(self.model, self.path)
        return True


class SeededEvalCallback(EvalCallback):
    """``EvalCallback`` that replays the same evaluation episodes every time.

    Before each evaluation the eval env is re-seeded with ``eval_seed`` (taking effect at
    ``evaluate_policy``'s reset); with one eval env and a deterministic policy the episode
    seeds are then identical across evaluations. ``evaluations.npz`` is written to a temp
    name by SB3 and renamed here (atomic); with ``append`` (a resumed run) the earlier
    evaluations in it are kept. The best mean reward restarts from -inf on resume.
    """

    def __init__(
        self,
        eval_env: VecEnv,
        eval_seed: int,
        log_dir: str | os.PathLike[str],
        append: bool = False,
        **kw: Any,
    ) -> None:
        self._final_log = Path(log_dir) / "evaluations.npz"
        self._final_log.parent.mkdir(parents=True, exist_ok=True)
        super().__init__(eval_env, log_path=str(log_dir), **kw)
        self.log_path = str(self._final_log.with_name(".evaluations.tmp.npz"))
        self.eval_seed = int(eval_seed)
        if append and self._final_log.exists():  # a resumed run keeps its earlier evaluations
            with np.load(self._final_log) as old:
                self.evaluations_timesteps = [int(t) for t in old["timesteps"]]
                self.evaluations_results = [list(r) for r in old["results"]]
                self.evaluations_length = [list(r) for r in old["ep_lengths"]]
                if "successes" in old:
                    self.evaluations_successes = [list(r) for r in old["successes"]]

    def _on_step(self) -> bool:
        due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if due:
            self.eval_env.seed(self.eval_seed)
        result = super()._on_step()
        if due and os.path.exists(self.log_path):
            os.replace(self.log_path, self._final_log)
        return result


def last_checkpoint(checkpoint_dir: str | os.PathLike[str]) -> Path | None:
    """The checkpoint with the most env steps in ``checkpoint_dir`` (``ppo_<N>_steps.zip``)."""
    folder = Path(checkpoint_dir)
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CHECKPOINT_RE.match(p.name))]
    return max(found)[1] if found else None


class TrainResult(NamedTuple):
    """What ``train`` returns.

    Attributes:
        model_path: the final model zip.
        num_timesteps: env steps the model has been trained for (resumed steps included).
        new_timesteps: env steps of this call.
        elapsed_s: wall time of ``learn`` in this call, seconds (evaluations included).
        steps_per_s: ``new_timesteps / elapsed_s``.
    """

    model_path: Path
    num_timesteps: int
    new_timesteps: int
    elapsed_s: float
    steps_per_s: float


def train(
    config: PPOConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    vec_cls: type[DummyVecEnv] | type[SubprocVecEnv] = SubprocVecEnv,
    progress_bar: bool = True,
    verbose: int = 0,
) -> TrainResult:
    """Train (or resume) PPO on ``config.env_id`` and save checkpoints, logs and models.

    Args:
        config: the run's config.
        run_dir: the run folder (layout in the module docstring); created if missing.
        resume: continue from the last checkpoint in ``run_dir/checkpoints`` (PPO.load +
            set_env + ``reset_num_timesteps=False``) up to ``config.n_timesteps``; starts
            from scratch when there is none.
        vec_cls: ``SubprocVecEnv`` (training) or ``DummyVecEnv`` (tests).
        progress_bar: SB3's tqdm/rich progress bar.
        verbose: SB3 verbosity.

    Returns:
        The final model path and the timing of this call.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", config.to_yaml())
    ckpt_dir = run_dir / "checkpoints"
    ckpt = last_checkpoint(ckpt_dir) if resume else None

    env_kwargs = config.env_settings()
    threads_before = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    model: PPO | None = None
    if ckpt is not None:
        model = PPO.load(ckpt, device=config.device)
    done = model.num_timesteps if model is not None else 0
    # Fresh training episodes after a resume: shift the env seeds by the steps already done.
    env = make_vec_env(
        config.n_envs,
        env_id=config.env_id,
        seed=config.seed + done,
        vec_cls=vec_cls,
        monitor_dir=run_dir / "monitor",
        monitor_append=ckpt is not None,
        **env_kwargs,
    )
    eval_env = make_vec_env(
        1,
        env_id=config.env_id,
        seed=config.eval_seed,
        vec_cls=DummyVecEnv,
        monitor_dir=run_dir / "eval",
        monitor_append=ckpt is not None,
        **env_kwargs,
    )
    try:
        if model is None:
            model = PPO(
                config.policy,
                env,
                tensorboard_log=str(run_dir / "tb"),
                verbose=verbose,
                **config.ppo_kwargs(),
            )
        else:
            model.set_env(env)
            model.tensorboard_log = str(run_dir / "tb")
        if is_vecenv_wrapped(model.get_env(), VecTransposeImage):
            # SB3 transposed the training images to channel-first; evaluate on the same stack.
            eval_env = VecTransposeImage(eval_env)
        callbacks: list[BaseCallback] = []
        if config.checkpoint_freq > 0:
            callbacks.append(
                AtomicCheckpointCallback(
                    save_freq=max(config.checkpoint_freq // config.n_envs, 1),
                    save_path=str(ckpt_dir),
                    name_prefix=CHECKPOINT_PREFIX,
                    verbose=verbose,
                )
            )
        if config.eval_freq > 0 and config.n_eval_episodes > 0:
            callbacks.append(
                SeededEvalCallback(
                    eval_env,
                    eval_seed=config.eval_seed,
                    log_dir=run_dir / "eval",
                    n_eval_episodes=config.n_eval_episodes,
                    eval_freq=max(config.eval_freq // config.n_envs, 1),
                    deterministic=True,
                    callback_on_new_best=SaveBestCallback(run_dir / "best_model.zip"),
                    append=ckpt is not None,
                    verbose=verbose,
                )
            )
        remaining = max(config.n_timesteps - model.num_timesteps, 0)
        start = time.perf_counter()
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                tb_log_name="PPO",
                reset_num_timesteps=ckpt is None,
                progress_bar=progress_bar,
            )
        elapsed = time.perf_counter() - start
        new_steps = model.num_timesteps - done
        final = save_model(model, run_dir / "final_model.zip")
        return TrainResult(
            model_path=final,
            num_timesteps=int(model.num_timesteps),
            new_timesteps=int(new_steps),
            elapsed_s=elapsed,
            steps_per_s=new_steps / elapsed if elapsed > 0 else float("nan"),
        )
    finally:
        env.close()
        eval_env.close()
        torch.set_num_threads(threads_before)
