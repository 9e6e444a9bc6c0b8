"""Active-perception Gymnasium envs: move a camera, run a two-view estimator, score its pose.

Shaped like Gymnasium's MuJoCo envs: one base class (``TabletopEnv``) with ``reset`` / ``step``
built from a few overridable pieces (``_parse_action``, ``_get_obs``, ``_get_rew`` returning the
reward and its terms), every reward term in ``info``, and episode limits from
``register(max_episode_steps=...)`` in ``envs/__init__.py``. The variants
(``TabletopSequentialEnv``, ``TabletopDiscreteEnv``) live in ``envs.variants``.

An episode: ``reset`` re-randomises the (compiled once) tabletop scene, samples a reference
camera on a cap around the target (``envs.viewpoints.sample_camera``, the datasets' sampler:
by default looking at the target with jitter), renders the reference view and
encodes it with the estimator (``PoseEstimator.encode_reference``), whose initial centre is
estimated *without ground-truth pose* (the network localises the object on the whole
image: its mask's centroid at the depth the mask's size gives; the analytic surrogate takes
the rendered visible mask's centroid at the prior depth).
Any estimator is used through the one ``PoseEstimator`` protocol, loaded by
``estimator.loading.load_estimator``; the env never branches on which one it holds.
``step`` moves the query camera to ``reference centre + displacement`` (displacement in
the reference camera frame), keeps it fixating that estimated centre, renders the query view,
runs the estimator on (reference, query) and scores the pose by ADD(-S).

Settings (constructor keyword arguments):

==================== ============================== =========================================
name                 default                        meaning (unit)
==================== ============================== =========================================
object               "mug"                          built-in name, "lmo:<id>" (LM-O model in
                                                    ``../shared/data/lmo/models``), a mesh path
                                                    (units from ``object_units``) or an
                                                    ``ObjectModel``
object_units         "m"                            units of a mesh file ("m", "cm", "mm")
estimator            "analytic"                     "analytic" (the SURROGATE error model of
                                                    ``estimator.analytic``), a checkpoint path
                                                    or a ``PoseEstimator`` (see
                                                    ``load_estimator``); one made for another
                                                    object -> ``ValueError``
scene_config         None                           ``SceneConfig`` or a mapping of its
                                                    fields (a YAML config's); width and
                                                    height not given: the estimator's
                                                    ``image_size`` or (when None) 160 x 120
                                                    pixels; other fields default
obs_size             64                             side of the "ref"/"query" observation
                                                    crops (pixels, >= 64)
crop_scale           2.0                            crop side = crop_scale x diameter at the
                                                    estimated centre's depth (-)
max_baseline         0.3                            displacement per unit action (m)
move_cost            0.1                            reward cost per metre of camera travel
success_threshold    0.1                            success: ADD(-S) < this x diameter (-)
success_bonus        1.0                            reward for a success (-)
dense_cap            1.0                            dense term = -min(ADD(-S) / d, dense_cap)
distance             (0.45, 0.75)                   reference camera distance to target (m)
elevation_deg        (25, 65)                       reference camera elevation (degrees)
azimuth_deg          (-180, 180)                    reference camera azimuth (degrees)
jitter_m             0.02                           look-at jitter of the reference camera,
                                                    uniform per axis (m)
aim_fraction         0.0                            the reference camera puts the (jittered)
                                                    target centre at a uniform pixel of this
                                                    central fraction of the image width and
                                                    height; 0: looks at it (-)
roll_deg             0.0                            reference camera roll about the ray to the
                                                    target, uniform in +-roll_deg (degrees)
min_visib_ref        0.1                            reference cameras are resampled (up to 10
                                                    tries) until this visible fraction (-)
min_camera_height    0.05                           the query camera centre stays above the
                                                    table plane z = 0 by this (m)
min_camera_distance  0.15                           and at least this far from the fixation
                                                    point (m)
prior_depth          None                           the surrogate's prior depth of the initial
                                                    centre (m); None: mean ``distance``
                                                    (learned estimators keep their own)
analytic_config      None                           ``AnalyticConfig`` of the surrogate
precision            None                           a network's convolutions: "auto" (bf16
                                                    where the CPU/GPU has bf16 units), "bf16"
                                                    or "fp32" (``estimator.precision``); None
                                                    keeps the estimator's own ("auto" for a
                                                    checkpoint path)
localisation         None                           which views pick a network's mask
                                                    component: "reference", "two-view",
                                                    "components" or "two-view-components"
                                                    (``estimator.stereo_localisation``);
                                                    None keeps the estimator's own
                                                    ("reference")
localisation_scale   None                           a network localises on the whole image
                                                    at this multiple of its input size, in
                                                    (0, 8], or at each of several (a
                                                    components localisation); None keeps
                                                    its own (1)
depth_hypotheses     None                           factors of a network's initial depth to
                                                    estimate at, the most confident kept
                                                    (``estimator.depth_hypotheses``, e.g.
                                                    (0.8, 1.0, 1.25)); None keeps its own
scene_reuse          1                              episodes per scene randomisation (a reset
                                                    with a seed always re-randomises)
render_mode          "rgb_array"                    only "rgb_array"
==================== ============================== =========================================

Action (``TabletopEnv``): ``Box(-1, 1, (3,), float32)``: the query camera displacement in
the reference camera frame (x right, y down, z forward), times ``max_baseline`` metres.
Out-of-range values are CLIPPED to [-1, 1]; NaN/inf or a wrong shape raise ``ValueError``.
The camera centre is then moved up to ``min_camera_height`` above the table and out to
``min_camera_distance`` from the fixation point where needed (``info["displacement_ref"]`` is
the displacement actually used).

Observation (``Dict``; nothing in it comes from the ground truth pose):

========== ================= ==================================================== =========
key        shape / dtype     content                                              unit
========== ================= ==================================================== =========
ref        (S, S, 3) uint8   reference image crop around the estimated centre     -
query      (S, S, 3) uint8   current query crop (= ref before the first move)     -
state[0:3] float32           current displacement, reference camera frame         m
state[3]   float32           number of moves made in this episode                 -
state[4]   float32           estimator confidence (0 before the first move)       [0, 1]
state[5:5+N] float32         per-keypoint spread of the estimate (0 before),      m
                             capped at 1 m
state[5+N:8+N] float32       estimated object centre, reference camera frame      m
                             (the initial centre before the first move)
========== ================= ==================================================== =========

Reward (``TabletopEnv``, ``TabletopDiscreteEnv``), with ``e = ADD(-S)`` of the estimate, ``d``
the diameter and ``travel_m`` the distance the camera moved:
``reward = success_bonus * [e < success_threshold * d] - min(e / d, dense_cap)
- move_cost * travel_m``; the three terms are ``info["reward_success"]``,
``info["reward_dense"]``, ``info["reward_move"]`` and sum to the reward.
``TabletopSequentialEnv`` rewards the improvement of the first two terms over the previous
estimate (see ``envs.variants``).

``info`` after a step: ``add``, ``add_s``, ``add_or_add_s`` (the one scored), ``is_success``,
``baseline_m``, ``travel_m``, ``T_ref_obj_est``, ``T_ref_obj_gt``, ``T_query_ref``, ``K``,
``T_world_cam_ref``, ``T_world_cam_query`` (OpenCV frame, MuJoCo's own camera pose converted),
``displacement_ref``, ``visib_fract_ref``, ``visib_fract_query``, ``estimator_kind``
(the estimator's ``kind``: "analytic-surrogate", "two-view", ...), ``confidence``, ``found``,
``step_index``, the reward terms and ``score`` (success + dense term of the current estimate).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.camera import look_at
from envs.objects import resolve_object
from envs.rendering import crop_square, draw_model_points, put_label, tile_horizontal
from envs.scene import SceneConfig, TabletopScene
from envs.scene_config import load_scene_config
from envs.viewpoints import ViewpointConfig, place_camera, sample_camera
from estimator import metrics
from estimator.geometry import invert_transform, project, relative_pose, transform_points
from estimator.loading import load_estimator
from estimator.objects import ObjectModel
from estimator.types import Estimate, Reference, View

if TYPE_CHECKING:
    from estimator.analytic import AnalyticConfig

DEFAULT_IMAGE_SIZE = (160, 120)
"""(W, H) of the rendered images, pixels, when neither ``scene_config`` nor the estimator
sets one."""
MIN_BASELINE_M = 1e-3
"""Below this baseline no estimate is made (placeholder pose, ``found=False``)."""
SPREAD_CAP_M = 1.0
"""Keypoint spreads in the observation are capped at this (the estimator may report inf)."""


class MoveResult(NamedTuple):
    """One query view and what was estimated from it (the env's state after a move)."""

    query: View
    estimate: Estimate
    displacement_ref: np.ndarray  # (3,) metres, reference camera frame
    T_query_ref: np.ndarray  # (4, 4)
    baseline_m: float
    travel_m: float
    add: float
    add_s: float
    err: float
    is_success: bool


class TabletopEnv(gym.Env):
    """One decision per episode: choose the query camera's displacement (baseline selection).

    See the module docstring for the settings, observation, reward and info tables.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        object: str | Path | ObjectModel = "mug",  # noqa: A002 (the documented setting name)
        estimator: Any = "analytic",
        scene_config: SceneConfig | Mapping[str, Any] | None = None,
        obs_size: int = 64,
        crop_scale: float = 2.0,
        max_baseline: float = 0.3,
        move_cost: float = 0.1,
        success_threshold: float = 0.1,
        success_bonus: float = 1.0,
        dense_cap: float = 1.0,
        distance: tuple[float, float] = (0.45, 0.75),
        elevation_deg: tuple[float, float] = (25.0, 65.0),
        azimuth_deg: tuple[float, float] = (-180.0, 180.0),
        jitter_m: float = 0.02,
        aim_fraction: float = 0.0,
        roll_deg: float = 0.0,
        min_visib_ref: float = 0.1,
        min_camera_height: float = 0.05,
        min_camera_distance: float = 0.15,
        prior_depth: float | None = None,
        analytic_config: AnalyticConfig | None = None,
        precision: str | None = None,
        localisation: str | None = None,
        localisation_scale: float | Sequence[float] | None = None,
        depth_hypotheses: Sequence[float] | None = None,
        scene_reuse: int = 1,
        object_units: str = "m",
        render_mode: str | None = "rgb_array",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        if (
            isinstance(obs_size, bool)
            or not isinstance(obs_size, (int, np.integer))
            or obs_size < 64
        ):
            raise ValueError(f"obs_size: expected an int >= 64 pixels, got {obs_size!r}")
        for name, value in (
            ("crop_scale", crop_scale),
            ("max_baseline", max_baseline),
            ("success_threshold", success_threshold),
            ("dense_cap", dense_cap),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
        for name, value in (
            ("move_cost", move_cost),
            ("success_bonus", success_bonus),
            ("jitter_m", jitter_m),
            ("min_camera_distance", min_camera_distance),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a non-negative finite number, got {value!r}")
        if not 0.0 <= aim_fraction <= 1.0:
            raise ValueError(f"aim_fraction: expected a fraction in [0, 1], got {aim_fraction!r}")
        if not 0.0 <= min_visib_ref <= 1.0:
            raise ValueError(f"min_visib_ref: expected a fraction in [0, 1], got {min_visib_ref!r}")
        if (
            isinstance(scene_reuse, bool)
            or not isinstance(scene_reuse, (int, np.integer))
            or scene_reuse < 1
        ):
            raise ValueError(f"scene_reuse: expected an int >= 1, got {scene_reuse!r}")
        self.render_mode = render_mode
        self.object_model = resolve_object(object, object_units)
        self.obs_size = int(obs_size)
        self.crop_scale = float(crop_scale)
        self.max_baseline = float(max_baseline)
        self.move_cost = float(move_cost)
        self.success_threshold = float(success_threshold)
        self.success_bonus = float(success_bonus)
        self.dense_cap = float(dense_cap)
        self.min_visib_ref = float(min_visib_ref)
        self.min_camera_height = float(min_camera_height)
        self.min_camera_distance = float(min_camera_distance)
        self.viewpoints = ViewpointConfig(  # the reference camera's sampler settings
            distance_m=tuple(distance),
            elevation_deg=tuple(elevation_deg),
            azimuth_deg=tuple(azimuth_deg),
            look_jitter_m=float(jitter_m),
            image_fraction=float(aim_fraction),
            roll_deg=float(roll_deg),
            max_move_m=self.max_baseline,
            min_camera_height=self.min_camera_height,
            min_camera_distance=self.min_camera_distance,
        )
        self.scene_reuse = int(scene_reuse)

        # Estimator first: its input size sets the default render size.
        self.estimator = load_estimator(
            estimator,
            self.object_model,
            prior_depth=float(np.mean(distance)) if prior_depth is None else prior_depth,
            analytic_config=analytic_config,
            precision=precision,
            localisation=localisation,
            localisation_scale=localisation_scale,
            depth_hypotheses=depth_hypotheses,
        )
        self.estimator_kind = self.estimator.kind
        self.prior_depth = float(self.estimator.prior_depth)
        if scene_config is None or isinstance(scene_config, Mapping):  # fields, e.g. from YAML
            W, H = self.estimator.image_size or DEFAULT_IMAGE_SIZE
            scene_config = load_scene_config(
                None, **{"width": W, "height": H, **(scene_config or {})}
            )
        elif not isinstance(scene_config, SceneConfig):
            raise ValueError(
                f"scene_config: expected a SceneConfig, a mapping of its fields or None, "
                f"got {type(scene_config).__name__}"
            )
        self.scene = TabletopScene(self.object_model, scene_config)
        self.K = self.scene.K
        self._image_size = (scene_config.width, scene_config.height)

        n_kp = int(self.object_model.keypoints.shape[0])
        img = spaces.Box(0, 255, (self.obs_size, self.obs_size, 3), np.uint8)
        self.observation_space = spaces.Dict(
            {
                "ref": img,
                "query": img,
                "state": spaces.Box(-np.inf, np.inf, (8 + n_kp,), np.float32),
            }
        )
        self.action_space = self._make_action_space()
        self._points_draw = np.asarray(self.object_model.points)[::3]
        self._scorer = metrics.PoseScorer.for_object(self.object_model)  # all mesh vertices
        self._ref: View | None = None
        self._result: MoveResult | None = None
        self._done = True
        self._episodes_on_scene = 0

    # ------------------------------------------------------------------ overridable pieces

    def _make_action_space(self) -> spaces.Space:
        return spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _parse_action(self, action: Any) -> tuple[np.ndarray, bool]:
        """Validate ``action``; return the displacement (3,), metres, reference frame, and stop."""
        a = self._box_action(action, 3)
        return a * self.max_baseline, False

    def _box_action(self, action: Any, dim: int) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"action: expected a ({dim},) float array, got {action!r}") from e
        if a.shape != (dim,):
            raise ValueError(f"action: expected shape ({dim},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected finite values, got {a}")
        return np.clip(a, -1.0, 1.0)  # out-of-range values are clipped (documented)

    def _score(self, res: MoveResult | None) -> tuple[float, float]:
        """(success term, dense term) of an estimate; the floor before the first estimate."""
        if res is None:
            return 0.0, -self.dense_cap
        d = self.object_model.diameter
        return self.success_bonus * float(res.is_success), -min(res.err / d, self.dense_cap)

    def _get_rew(self, res: MoveResult, prev: MoveResult | None) -> tuple[float, dict[str, float]]:
        """The reward and its terms (they sum to the reward)."""
        success, dense = self._score(res)
        terms = {
            "reward_success": success,
            "reward_dense": dense,
            "reward_move": -self.move_cost * res.travel_m,
        }
        return float(sum(terms.values())), terms

    def _is_terminal(self, n_moves: int) -> tuple[bool, bool]:
        """(terminated, truncated) after ``n_moves`` moves."""
        return True, False

    def _estimate(self, query: View, T_query_ref: np.ndarray) -> Estimate:
        """The estimator on the reference and this query view (baseline > 1 mm)."""
        return self.estimator.estimate(
            self._ref_enc, query, T_query_ref, center=self._center_ref, rng=self.np_random
        )

    def _on_move(self, res: MoveResult) -> None:
        """Called once a move is taken (after its reward), not for ``try_displacements``."""

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: new scene (see ``scene_reuse``), reference view and centre."""
        super().reset(seed=seed)
        rng = self.np_random
        if seed is not None or self._episodes_on_scene % self.scene_reuse == 0:
            self.scene.reset(int(rng.integers(2**31 - 1)))
            self._episodes_on_scene = 0
        self._episodes_on_scene += 1
        for _ in range(10):
            T_world_ref = sample_camera(
                rng, self.scene.target_center_world, self.K, self._image_size, self.viewpoints
            )
            ref = self.scene.render(T_world_ref, with_depth=False, with_masks=True)
            if ref.visib_fract >= self.min_visib_ref:
                break
        self._ref = ref
        self._T_world_ref = ref.T_world_cam
        self._ref_enc: Reference = self.estimator.encode_reference(ref)
        self._center_ref = np.asarray(self._ref_enc.center_ref, np.float64)  # (3,) ref frame, m
        self._center_world = transform_points(self._T_world_ref, self._center_ref[None])[0]
        self._ref_crop = self._crop(ref.rgb, np.eye(4))
        self._query_crop = self._ref_crop
        self._result = None
        self._n_moves = 0
        self._position_world = self._T_world_ref[:3, 3].copy()
        self._done = False
        info = {
            "K": self.K.copy(),
            "T_world_cam_ref": ref.T_world_cam,
            "visib_fract_ref": float(ref.visib_fract),
            "estimator_kind": self.estimator_kind,
            "center_init_ref": self._center_ref.copy(),
        }
        return self._get_obs(), info

    def step(self, action: Any):
        """Move the query camera, estimate, score (see the module docstring)."""
        if self._ref is None:
            raise RuntimeError("step() called before reset(): call env.reset() first")
        if self._done:
            raise RuntimeError("step() called after the episode ended: call env.reset() first")
        displacement, stop = self._parse_action(action)
        if stop and self._result is not None:
            terms = {"reward_success": 0.0, "reward_dense": 0.0, "reward_move": 0.0}
            self._done = True
            info = self._get_info(self._result, terms, travel_m=0.0)
            return self._get_obs(), 0.0, True, False, info
        prev = self._result
        res = self._move(displacement)
        reward, terms = self._get_rew(res, prev)
        self._result = res
        self._on_move(res)
        self._n_moves += 1
        terminated, truncated = self._is_terminal(self._n_moves)
        self._done = terminated or truncated
        return self._get_obs(), reward, terminated, truncated, self._get_info(res, terms)

    def try_displacements(self, displacements_m: np.ndarray) -> list[dict]:
        """Score candidate moves from the current state without taking them (GROUND TRUTH).

        An analysis tool for the oracle policy and candidate sweeps, never for an agent: for
        each displacement it renders the query view, runs the estimator and scores the pose
        exactly as :meth:`step` would, then restores the episode's state, so one reset serves
        every candidate (instead of one reset per candidate). Candidate k's result is what
        ``step`` with that displacement would return now.

        Args:
            displacements_m: (K, 3) query displacements in the reference camera frame, metres
                (each component within ``max_baseline``).

        Returns:
            K ``info`` dicts as :meth:`step` returns them, each with its ``"reward"`` added.
        """
        if self._ref is None or self._done:
            raise RuntimeError("try_displacements() needs a running episode: call env.reset()")
        c = np.asarray(displacements_m, np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or not np.all(np.isfinite(c)):
            raise ValueError(f"displacements_m: expected finite shape (K, 3), got {c.shape}")
        if np.abs(c).max(initial=0.0) > self.max_baseline + 1e-9:
            raise ValueError(
                f"displacements_m: expected components within +-max_baseline={self.max_baseline}"
            )
        # the state a move changes, including the random stream (the analytic surrogate draws
        # its noise from it), so candidate k scores exactly as ``step`` would with it now
        rng_state = self.np_random.bit_generator.state
        saved = (self._position_world.copy(), self._query_crop)
        out = []
        try:
            for d in c:
                res = self._move(d)
                reward, terms = self._get_rew(res, self._result)
                out.append({**self._get_info(res, terms), "reward": reward})
                self._position_world, self._query_crop = saved[0].copy(), saved[1]
                self.np_random.bit_generator.state = rng_state
        finally:
            self._position_world, self._query_crop = saved
            self.np_random.bit_generator.state = rng_state
        return out

    def render(self) -> np.ndarray | None:
        """Reference | query | estimated model points on the reference view, (H, 3W + 4, 3)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None")
            return None
        if self._ref is None:
            raise RuntimeError("render() called before reset()")
        ref = self._ref.rgb
        if self._result is None:
            return tile_horizontal([ref, ref, ref.copy()])
        res = self._result
        overlay = draw_model_points(ref, res.estimate.T_ref_obj, self._points_draw, self.K)
        label = f"ADD {100 * res.err:.1f} cm {'ok' if res.is_success else 'x'}"
        return tile_horizontal([ref, res.query.rgb, put_label(overlay, label)])

    def close(self) -> None:
        """Free the scene's renderer."""
        if getattr(self, "scene", None) is not None:
            self.scene.close()

    # ------------------------------------------------------------------ internals

    def _crop(self, rgb: np.ndarray, T_cam_ref: np.ndarray) -> np.ndarray:
        """Observation crop around the estimated initial centre seen from camera ``cam``."""
        p = transform_points(T_cam_ref, self._center_ref[None])  # (1, 3)
        uv, z = project(p, self.K)
        side = self.crop_scale * self.object_model.diameter * self.K[0, 0] / max(float(z[0]), 0.05)
        return crop_square(rgb, uv[0], side, self.obs_size)

    def _camera_position(self, displacement_ref: np.ndarray) -> np.ndarray:
        """World camera centre for a displacement, kept above the table and off the target."""
        eye = transform_points(self._T_world_ref, displacement_ref[None])[0]
        return place_camera(
            eye, self._center_world, self._T_world_ref, self.min_camera_height,
            self.min_camera_distance,
        )  # fmt: skip

    def render_move(self, displacement_ref: np.ndarray) -> tuple[View, np.ndarray, np.ndarray]:
        """The query view a displacement gives now, without taking the move.

        The view carries the GROUND TRUTH (its pose and masks): for scoring tools such as
        ``agents.sequential_replay``, never for an agent.

        Args:
            displacement_ref: (3,) displacement from the reference camera centre, reference
                camera frame, metres (moved above the table and off the target as ``step``).

        Returns:
            (query view, T_query_ref (4, 4), the camera centre in the world (3,), metres).
        """
        if self._ref is None:
            raise RuntimeError("render_move() called before reset()")
        eye = self._camera_position(np.asarray(displacement_ref, np.float64))
        T_world_query = look_at(eye, self._center_world)
        query = self.scene.render(T_world_query, with_depth=False, with_masks=True)
        T_query_ref = relative_pose(query.T_cam_world, self._ref.T_cam_world)
        return query, T_query_ref, eye

    def _move(self, displacement_ref: np.ndarray) -> MoveResult:
        query, T_query_ref, eye = self.render_move(displacement_ref)
        ref = self._ref
        disp_used = transform_points(invert_transform(self._T_world_ref), eye[None])[0]
        baseline = float(np.linalg.norm(disp_used))
        travel = float(np.linalg.norm(eye - self._position_world))
        self._position_world = eye
        if baseline <= MIN_BASELINE_M:  # no baseline, no estimate
            est = Estimate.not_found(self.object_model.keypoints, self._center_ref)
        else:
            est = self._estimate(query, T_query_ref)
        T_gt = ref.T_cam_obj
        add = self._scorer.add(est.T_ref_obj, T_gt)
        add_s = self._scorer.add_s(est.T_ref_obj, T_gt)
        err = add_s if self.object_model.is_symmetric else add
        ok = bool(self._scorer.success(err, self.success_threshold))
        self._query_crop = self._crop(query.rgb, T_query_ref)
        return MoveResult(query, est, disp_used, T_query_ref, baseline, travel, add, add_s, err, ok)

    def _get_obs(self) -> dict[str, np.ndarray]:
        n_kp = self.object_model.keypoints.shape[0]
        state = np.zeros(8 + n_kp, np.float32)
        state[3] = self._n_moves
        if self._result is None:
            state[5 + n_kp :] = self._center_ref
        else:
            est = self._result.estimate
            state[0:3] = self._result.displacement_ref
            state[4] = est.confidence
            state[5 : 5 + n_kp] = np.minimum(
                np.nan_to_num(est.keypoint_spread, posinf=SPREAD_CAP_M), SPREAD_CAP_M
            )
            center = transform_points(est.T_ref_obj, self.object_model.center[None])[0]
            state[5 + n_kp :] = center
        return {"ref": self._ref_crop.copy(), "query": self._query_crop.copy(), "state": state}

    def _get_info(
        self, res: MoveResult, terms: dict[str, float], travel_m: float | None = None
    ) -> dict:
        success, dense = self._score(res)
        return {
            "add": res.add,
            "add_s": res.add_s,
            "add_or_add_s": res.err,
            "is_success": res.is_success,
            "baseline_m": res.baseline_m,
            "travel_m": res.travel_m if travel_m is None else travel_m,
            "T_ref_obj_est": res.estimate.T_ref_obj.copy(),
            "T_ref_obj_gt": self._ref.T_cam_obj.copy(),
            "T_query_ref": res.T_query_ref.copy(),
            "K": self.K.copy(),
            "T_world_cam_ref": self._T_world_ref.copy(),
            "T_world_cam_query": res.query.T_world_cam,
            "displacement_ref": res.displacement_ref.copy(),
            "visib_fract_ref": float(self._ref.visib_fract),
            "visib_fract_query": float(res.query.visib_fract),
            "estimator_kind": self.estimator_kind,
            "confidence": float(res.estimate.confidence),
            "found": bool(res.estimate.found),
            "step_index": self._n_moves,
            "score": success + dense,
            **terms,
        }
