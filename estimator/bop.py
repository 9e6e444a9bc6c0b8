"""Read and write datasets in the BOP format; write BOP results CSVs.

Layout of a scene (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    {split_dir}/{scene_id:06d}/
        rgb/{im_id:06d}.png                 uint8 RGB (``.jpg`` is also read)
        depth/{im_id:06d}.png               uint16, depth_mm = value * depth_scale
        mask/{im_id:06d}_{gt_idx:06d}.png   uint8 0/255 full (amodal) mask
        mask_visib/{im_id:06d}_{gt_idx:06d}.png   uint8 0/255 visible mask
        scene_gt.json        {im_id: [{cam_R_m2c (9, row-wise), cam_t_m2c (mm), obj_id}]}
        scene_camera.json    {im_id: {cam_K (9, row-wise), depth_scale, cam_R_w2c, cam_t_w2c (mm)}}
        scene_gt_info.json   {im_id: [{bbox_obj, bbox_visib ([x, y, w, h]), px_count_all,
                                       px_count_valid, px_count_visib, visib_fract}]}
        .done                written last by this module's writer: the scene is complete

Units on disk are BOP's (millimetres); in memory they are the project's (metres).
Every file is written to a temporary name in the same folder and renamed (atomic).

Reader policy (for any BOP scene folder, real or rendered):
    * ``scene_camera.json`` is required; ``scene_gt.json``, ``scene_gt_info.json``, ``depth/``,
      ``mask/`` and ``mask_visib/`` are optional (the matching ``View`` fields are then None).
    * Corrupt JSON, an image id that is not a non-negative integer, ``scene_gt.json`` ids that
      ``scene_camera.json`` lacks, a ``cam_R_m2c`` farther than 0.02 from a rotation (closer
      ones, as in real annotations, are projected onto SO(3) by SVD), a missing or unreadable rgb
      image, a depth map or mask whose size differs from the rgb image: a ``BopFormatError``
      (a ``ValueError``) or ``FileNotFoundError`` naming the file.
    * Image size versus ``cam_K``: ``K`` alone does not fix the size, so the rule is that the
      principal point must lie inside the image (``0 <= cx < W``, ``0 <= cy < H``); otherwise a
      ``BopFormatError`` naming the rgb file (the image was resized without rescaling ``K``).
    * File names are built from integer ids only, and checked to stay inside the scene folder.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import cv2
import numpy as np

from estimator.geometry import check_intrinsics, check_rigid, invert_transform, make_transform
from estimator.types import View

if TYPE_CHECKING:
    from estimator.objects import ObjectModel

__all__ = [
    "RENDER_INFO",
    "BopFormatError",
    "bop_dataset_name",
    "clear_scene",
    "ResultRow",
    "ViewMeta",
    "ViewRecord",
    "finish_scene",
    "is_scene_complete",
    "list_scene_dirs",
    "load_view",
    "per_image_times",
    "read_results_csv",
    "read_scene",
    "read_scene_meta",
    "relative_pose_from_objects",
    "results_filename",
    "write_models",
    "write_results_csv",
    "write_scene",
    "write_view",
]

DONE_MARKER = ".done"
# rotations read from JSON farther than this from SO(3) are errors; closer ones are projected
_ROTATION_ATOL = 0.02
_IMAGE_DIRS = ("rgb", "depth", "mask", "mask_visib")
_SCENE_JSONS = ("scene_gt.json", "scene_camera.json", "scene_gt_info.json")


class BopFormatError(ValueError):
    """A BOP file is corrupt or inconsistent; the message names the file."""


class ViewRecord(NamedTuple):
    """The JSON entries of one written image (values as stored, BOP units).

    Attributes:
        gt: entry of ``scene_gt.json`` (a one-element list: the target object).
        camera: entry of ``scene_camera.json``.
        gt_info: entry of ``scene_gt_info.json`` (a one-element list).
    """

    gt: list[dict[str, Any]]
    camera: dict[str, Any]
    gt_info: list[dict[str, Any]]


class ViewMeta(NamedTuple):
    """What the JSONs say about one image, without loading the pixels.

    Attributes:
        scene_dir: the scene folder.
        scene_id: scene id (from the folder name, or -1 if it is not an integer).
        im_id: image id.
        rgb_path: path of the rgb image (exists).
        depth_path: path of the depth image, or None when absent.
        mask_path: path of the full mask of the selected object, or None.
        mask_visib_path: path of the visible mask of the selected object, or None.
        K: (3, 3) float64 intrinsics.
        depth_scale: multiply stored depth values by this to get millimetres.
        T_cam_world: (4, 4) float64 world-to-camera, metres; identity if unknown.
        has_world_pose: whether ``scene_camera.json`` gave ``cam_R_w2c``/``cam_t_w2c``.
        T_cam_obj: (4, 4) float64 pose of the selected object, metres, or None.
        visib_fract: visible fraction of the selected object, or None.
        obj_id: the selected object id, or None when the scene has no ground truth.
    """

    scene_dir: Path
    scene_id: int
    im_id: int
    rgb_path: Path
    depth_path: Path | None
    mask_path: Path | None
    mask_visib_path: Path | None
    K: np.ndarray
    depth_scale: float
    T_cam_world: np.ndarray
    has_world_pose: bool
    T_cam_obj: np.ndarray | None
    visib_fract: float | None
    obj_id: int | None


class ResultRow(NamedTuple):
    """One pose estimate for a BOP results CSV.

    Attributes:
        scene_id: BOP scene id.
        im_id: BOP image id.
        obj_id: BOP object id.
        score: confidence (higher is better).
        R: (3, 3) rotation of ``T_cam_obj``.
        t: (3,) translation of ``T_cam_obj``, metres (written in mm).
        time_s: run time for the image, seconds (-1 if unknown; BOP wants one value per image).
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time_s: float


# ----------------------------------------------------------------------------- atomic I/O


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, json.dumps(obj, indent=1).encode())


def _atomic_write_png(path: Path, image: np.ndarray, compression: int = 1) -> None:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    _atomic_write_bytes(path, buf.tobytes())


# ----------------------------------------------------------------------------- writing


def _bbox(mask: np.ndarray | None) -> list[int]:
    if mask is None or not mask.any():
        return [-1, -1, -1, -1]
    ys, xs = np.nonzero(mask)
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1]


def _pose_to_bop(T: np.ndarray) -> tuple[list[float], list[float]]:
    T = np.asarray(T, dtype=np.float64)
    return T[:3, :3].reshape(-1).tolist(), (T[:3, 3] * 1000.0).tolist()


def _scene_dir(split_dir: Path | str, scene_id: int) -> Path:
    if int(scene_id) != scene_id or scene_id < 0:
        raise ValueError(f"scene_id: expected a non-negative integer, got {scene_id!r}")
    return Path(split_dir) / f"{int(scene_id):06d}"


def _check_view(view: View) -> None:
    H, W = view.height, view.width
    if view.rgb.shape != (H, W, 3) or view.rgb.dtype != np.uint8:
        raise ValueError(
            f"view.rgb: expected (H, W, 3) uint8, got {view.rgb.shape} {view.rgb.dtype}"
        )
    for name in ("depth", "mask", "mask_visib"):
        a = getattr(view, name)
        if a is not None and a.shape != (H, W):
            raise ValueError(f"view.{name}: expected shape {(H, W)}, got {a.shape}")
    check_intrinsics("view.K", np.asarray(view.K))
    check_rigid("view.T_cam_world", np.asarray(view.T_cam_world))
    if view.T_cam_obj is None:
        raise ValueError("view.T_cam_obj: expected the target's ground-truth pose, got None")
    check_rigid("view.T_cam_obj", np.asarray(view.T_cam_obj))


def write_view(
    split_dir: Path | str,
    scene_id: int,
    im_id: int,
    view: View,
    obj_id: int,
    depth_scale: float = 0.1,
) -> ViewRecord:
    """Write one view's images (rgb, depth, mask, mask_visib) and return its JSON entries.

    The JSONs themselves are written by :func:`finish_scene` once all views are written.

    Args:
        split_dir: the split folder (e.g. ``{root}/train``).
        scene_id: scene id (folder ``{scene_id:06d}``).
        im_id: image id (file ``{im_id:06d}.png``).
        view: the view; needs ``T_cam_obj``; ``depth``, masks, ``visib_fract`` are optional.
        obj_id: the target's BOP object id.
        depth_scale: stored value = depth in mm / depth_scale (BOP: 0.1 means 0.1 mm units,
            which covers depths up to 6.55 m; farther or non-finite depths are stored as 0,
            BOP's "no depth", with a warning).

    Returns:
        The view's entries of scene_gt.json, scene_camera.json and scene_gt_info.json.
    """
    if int(im_id) != im_id or im_id < 0:
        raise ValueError(f"im_id: expected a non-negative integer, got {im_id!r}")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a positive value, got {depth_scale}")
    _check_view(view)
    scene_dir = _scene_dir(split_dir, scene_id)
    name = f"{int(im_id):06d}"
    _atomic_write_png(scene_dir / "rgb" / f"{name}.png", cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR))
    px_valid = -1
    if view.depth is not None:
        depth_units = np.round(np.asarray(view.depth, np.float64) * (1000.0 / depth_scale))
        too_far = ~(depth_units <= 65535)  # also NaN
        if too_far.any():
            warnings.warn(
                f"depth beyond {65535 * depth_scale / 1000:.2f} m (the uint16 range at "
                f"depth_scale={depth_scale}) stored as 0 (no depth, as in BOP)",
                stacklevel=2,
            )
            depth_units[too_far] = 0
        depth_u16 = np.clip(depth_units, 0, 65535).astype(np.uint16)
        _atomic_write_png(scene_dir / "depth" / f"{name}.png", depth_u16)
    for folder, mask in (("mask", view.mask), ("mask_visib", view.mask_visib)):
        if mask is not None:
            m = np.asarray(mask, bool).astype(np.uint8) * 255
            _atomic_write_png(scene_dir / folder / f"{name}_000000.png", m)
    px_all = int(np.count_nonzero(view.mask)) if view.mask is not None else -1
    px_visib = int(np.count_nonzero(view.mask_visib)) if view.mask_visib is not None else -1
    if view.depth is not None and view.mask_visib is not None:
        px_valid = int(np.count_nonzero(view.mask_visib & (np.asarray(view.depth) > 0)))
    if view.visib_fract is not None:
        visib_fract = float(view.visib_fract)
    elif px_all > 0 and px_visib >= 0:
        visib_fract = px_visib / px_all
    else:
        visib_fract = 0.0 if px_all == 0 else -1.0
    R_m2c, t_m2c = _pose_to_bop(view.T_cam_obj)
    R_w2c, t_w2c = _pose_to_bop(view.T_cam_world)
    return ViewRecord(
        gt=[{"cam_R_m2c": R_m2c, "cam_t_m2c": t_m2c, "obj_id": int(obj_id)}],
        camera={
            "cam_K": np.asarray(view.K, np.float64).reshape(-1).tolist(),
            "depth_scale": float(depth_scale),
            "cam_R_w2c": R_w2c,
            "cam_t_w2c": t_w2c,
        },
        gt_info=[
            {
                "bbox_obj": _bbox(view.mask),
                "bbox_visib": _bbox(view.mask_visib),
                "px_count_all": px_all,
                "px_count_valid": px_valid,
                "px_count_visib": px_visib,
                "visib_fract": visib_fract,
            }
        ],
    )


def finish_scene(split_dir: Path | str, scene_id: int, records: dict[int, ViewRecord]) -> Path:
    """Write the scene's three JSONs, then the ``.done`` marker (in that order).

    Args:
        split_dir: the split folder.
        scene_id: scene id.
        records: ``{im_id: ViewRecord}`` from :func:`write_view`.

    Returns:
        The scene folder.
    """
    scene_dir = _scene_dir(split_dir, scene_id)
    ids = sorted(records)
    _atomic_write_json(scene_dir / "scene_gt.json", {str(i): records[i].gt for i in ids})
    _atomic_write_json(scene_dir / "scene_camera.json", {str(i): records[i].camera for i in ids})
    _atomic_write_json(scene_dir / "scene_gt_info.json", {str(i): records[i].gt_info for i in ids})
    _atomic_write_bytes(scene_dir / DONE_MARKER, f"{len(ids)}\n".encode())
    return scene_dir


def is_scene_complete(split_dir: Path | str, scene_id: int) -> bool:
    """Whether this module's writer finished the scene (its ``.done`` marker exists)."""
    return (_scene_dir(split_dir, scene_id) / DONE_MARKER).is_file()


def clear_scene(split_dir: Path | str, scene_id: int) -> None:
    """Remove what the writer puts in a scene folder (before rewriting an incomplete scene)."""
    scene_dir = _scene_dir(split_dir, scene_id)
    (scene_dir / DONE_MARKER).unlink(missing_ok=True)
    for name in _SCENE_JSONS:
        (scene_dir / name).unlink(missing_ok=True)
    for name in _IMAGE_DIRS:
        shutil.rmtree(scene_dir / name, ignore_errors=True)
    if scene_dir.is_dir():
        for tmp in scene_dir.glob(".*.tmp"):  # left by a writer killed mid-file
            tmp.unlink(missing_ok=True)


def write_scene(
    split_dir: Path | str,
    scene_id: int,
    views: Sequence[View],
    obj_id: int,
    depth_scale: float = 0.1,
) -> Path:
    """Write a whole scene (images, JSONs, ``.done``), replacing what was there.

    Image ids are ``view.im_id`` when every view has one, else 0, 1, ... in order.

    Args:
        split_dir: the split folder (e.g. ``{root}/train``).
        scene_id: scene id.
        views: the views, each with ``T_cam_obj`` of the target.
        obj_id: the target's BOP object id.
        depth_scale: see :func:`write_view`.

    Returns:
        The scene folder.
    """
    if len(views) == 0:
        raise ValueError("views: expected at least one view, got none")
    ids = [v.im_id for v in views]
    if any(i is None for i in ids):
        ids = list(range(len(views)))
    if len(set(ids)) != len(ids):
        raise ValueError(f"views: expected distinct im_id values, got {ids}")
    clear_scene(split_dir, scene_id)
    records = {
        int(i): write_view(split_dir, scene_id, int(i), v, obj_id, depth_scale)
        for i, v in zip(ids, views, strict=True)
    }
    return finish_scene(split_dir, scene_id, records)


def write_models(
    models_dir: Path | str,
    objects: Sequence[ObjectModel],
    obj_ids: Sequence[int] | None = None,
) -> Path:
    """Write object meshes as BOP models: ``obj_{id:06d}.ply`` (mm) and ``models_info.json``.

    Args:
        models_dir: output folder (e.g. ``{root}/models``).
        objects: the objects (meshes in metres; written in mm with their vertex colours).
        obj_ids: BOP ids (positive, distinct); defaults to each object's ``obj_id``.

    Returns:
        The models folder.
    """
    models_dir = Path(models_dir)
    ids = [int(o.obj_id) for o in objects] if obj_ids is None else [int(i) for i in obj_ids]
    if len(ids) != len(objects):
        raise ValueError(f"obj_ids: expected {len(objects)} ids, got {len(ids)}")
    if any(i <= 0 for i in ids) or len(set(ids)) != len(ids):
        raise ValueError(f"obj_ids: expected distinct positive BOP ids, got {ids} (pass obj_ids)")
    info: dict[str, Any] = {}
    info_path = models_dir / "models_info.json"
    if info_path.is_file():  # keep entries of other objects already written
        info = _load_json(info_path)
    for obj, i in zip(objects, ids, strict=True):
        mesh_mm = obj.mesh.copy()
        mesh_mm.apply_scale(1000.0)
        _atomic_write_bytes(models_dir / f"obj_{i:06d}.ply", mesh_mm.export(file_type="ply"))
        lo, hi = mesh_mm.bounds
        entry: dict[str, Any] = {
            "diameter": float(obj.diameter) * 1000.0,
            "min_x": round(float(lo[0]), 6),
            "min_y": round(float(lo[1]), 6),
            "min_z": round(float(lo[2]), 6),
            "size_x": round(float(hi[0] - lo[0]), 6),
            "size_y": round(float(hi[1] - lo[1]), 6),
            "size_z": round(float(hi[2] - lo[2]), 6),
            "name": str(obj.name),  # not a BOP key (the toolkit ignores it): the object's name
        }
        if bool(obj.is_symmetric):
            syms = []
            for S in np.asarray(obj.symmetries, np.float64):
                if np.allclose(S, np.eye(4), atol=1e-9):
                    continue  # BOP lists only the non-identity transforms
                S_mm = S.copy()
                S_mm[:3, 3] *= 1000.0
                syms.append(S_mm.reshape(-1).tolist())
            if syms:
                entry["symmetries_discrete"] = syms
        info[str(i)] = entry
    _atomic_write_json(info_path, dict(sorted(info.items(), key=lambda kv: int(kv[0]))))
    return models_dir


# ----------------------------------------------------------------------------- reading


def _load_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise BopFormatError(f"{path}: corrupt JSON ({e})") from e
    except UnicodeDecodeError as e:
        raise BopFormatError(f"{path}: not a UTF-8 JSON file ({e})") from e


def _inside(root: Path, path: Path) -> Path:
    root_n = os.path.normpath(os.path.abspath(root))
    path_n = os.path.normpath(os.path.abspath(path))
    if os.path.commonpath([root_n, path_n]) != root_n:
        raise BopFormatError(f"{path}: resolves outside the dataset folder {root}")
    return path


def _parse_ids(path: Path, d: Any) -> dict[int, Any]:
    if not isinstance(d, dict):
        raise BopFormatError(
            f"{path}: expected a JSON object keyed by image id, got {type(d).__name__}"
        )
    out: dict[int, Any] = {}
    for k, v in d.items():
        if not (isinstance(k, str) and k.isascii() and k.isdigit()):
            raise BopFormatError(f"{path}: image id {k!r} is not a non-negative integer")
        if int(k) in out:  # "0" and "00" name the same image
            raise BopFormatError(f"{path}: image id {int(k)} appears twice (as {k!r})")
        out[int(k)] = v
    return out


def _floats(path: Path, im_id: int, entry: dict, key: str, n: int) -> np.ndarray:
    try:
        a = np.asarray(entry[key], dtype=np.float64).reshape(-1)
    except (KeyError, TypeError, ValueError) as e:
        raise BopFormatError(f"{path}: image {im_id}: missing or invalid {key!r} ({e})") from e
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise BopFormatError(f"{path}: image {im_id}: {key!r} expected {n} finite numbers, got {a}")
    return a


def _pose_from_bop(path: Path, im_id: int, entry: dict, r_key: str, t_key: str) -> np.ndarray:
    R = _floats(path, im_id, entry, r_key, 9).reshape(3, 3)
    t = _floats(path, im_id, entry, t_key, 3) / 1000.0
    try:
        check_rigid(r_key, make_transform(R, t), atol=_ROTATION_ATOL)
    except ValueError as e:
        raise BopFormatError(f"{path}: image {im_id}: {e}") from e
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-9:
        # real annotations (LM-O) deviate from SO(3) by up to ~3e-3: project (SVD)
        U, _, Vt = np.linalg.svd(R)
        R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return make_transform(R, t)


def _find_image(folder: Path, stem: str) -> Path | None:
    for ext in (".png", ".jpg", ".jpeg", ".tif"):
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


def list_scene_dirs(root: Path | str) -> list[Path]:
    """BOP scene folders under ``root`` (a scene folder or a split folder).

    ``root`` itself if it holds ``scene_camera.json``, else its sub-folders that do (sorted).

    Args:
        root: a scene folder or a split folder.

    Returns:
        Scene folders.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: dataset folder not found")
    if (root / "scene_camera.json").is_file():
        return [root]
    return sorted(p for p in root.iterdir() if (p / "scene_camera.json").is_file())


def read_scene_meta(scene_dir: Path | str, obj_id: int | None = None) -> list[ViewMeta]:
    """Parse a BOP scene's JSONs into per-image metadata (no pixels loaded).

    Args:
        scene_dir: a BOP scene folder.
        obj_id: the object to select in ``scene_gt.json``; may be None when the scene holds
            a single object id (or no ground truth).

    Returns:
        One ``ViewMeta`` per image of ``scene_camera.json``, sorted by image id. Images where
        ``obj_id`` is absent get ``T_cam_obj``/masks None. The first instance is used when
        an object appears more than once in an image.
    """
    scene_dir = Path(scene_dir)
    if not scene_dir.is_dir():
        raise FileNotFoundError(f"{scene_dir}: scene folder not found")
    cam_path = scene_dir / "scene_camera.json"
    if not cam_path.is_file():
        raise FileNotFoundError(f"{cam_path}: required file not found")
    cameras = _parse_ids(cam_path, _load_json(cam_path))
    gt_path = scene_dir / "scene_gt.json"
    gts = _parse_ids(gt_path, _load_json(gt_path)) if gt_path.is_file() else {}
    info_path = scene_dir / "scene_gt_info.json"
    infos = _parse_ids(info_path, _load_json(info_path)) if info_path.is_file() else {}
    extra = sorted(set(gts) - set(cameras))
    if extra:
        raise BopFormatError(f"{gt_path}: image ids {extra[:5]} are missing from {cam_path.name}")
    extra = sorted(set(infos) - set(cameras))
    if extra:
        raise BopFormatError(f"{info_path}: image ids {extra[:5]} are missing from {cam_path.name}")
    for im_id, entries in gts.items():
        if not isinstance(entries, list) or not all(
            isinstance(e, dict) and "obj_id" in e for e in entries
        ):
            raise BopFormatError(f"{gt_path}: image {im_id}: expected a list of {{obj_id, ...}}")
    present = sorted({int(e["obj_id"]) for entries in gts.values() for e in entries})
    if obj_id is None and len(present) > 1:
        raise ValueError(f"obj_id: {gt_path} holds objects {present}; pass obj_id to choose one")
    if obj_id is None and present:
        obj_id = present[0]
    if obj_id is not None and gts and obj_id not in present:
        raise ValueError(f"obj_id: object {obj_id} not in {gt_path} (objects: {present})")
    try:
        scene_id = int(scene_dir.name)
    except ValueError:
        scene_id = -1

    metas = []
    for im_id in sorted(cameras):
        cam = cameras[im_id]
        if not isinstance(cam, dict):
            raise BopFormatError(f"{cam_path}: image {im_id}: expected an object")
        K = _floats(cam_path, im_id, cam, "cam_K", 9).reshape(3, 3)
        try:
            check_intrinsics("cam_K", K)
        except ValueError as e:
            raise BopFormatError(f"{cam_path}: image {im_id}: {e}") from e
        depth_scale = float(cam.get("depth_scale", 1.0))
        has_world = "cam_R_w2c" in cam and "cam_t_w2c" in cam
        T_cam_world = (
            _pose_from_bop(cam_path, im_id, cam, "cam_R_w2c", "cam_t_w2c")
            if has_world
            else np.eye(4)
        )
        stem = f"{im_id:06d}"
        rgb_path = _find_image(_inside(scene_dir, scene_dir / "rgb"), stem)
        if rgb_path is None:
            gray = _find_image(scene_dir / "gray", stem)
            if gray is None:
                raise FileNotFoundError(
                    f"{scene_dir / 'rgb' / (stem + '.png')}: rgb image not found"
                )
            rgb_path = gray
        depth_path = _find_image(scene_dir / "depth", stem)
        T_cam_obj = visib = mask_path = mask_visib_path = None
        gt_idx = next(
            (j for j, e in enumerate(gts.get(im_id, [])) if int(e["obj_id"]) == obj_id), None
        )
        if gt_idx is not None:
            T_cam_obj = _pose_from_bop(gt_path, im_id, gts[im_id][gt_idx], "cam_R_m2c", "cam_t_m2c")
            mstem = f"{stem}_{gt_idx:06d}"
            mask_path = _find_image(_inside(scene_dir, scene_dir / "mask"), mstem)
            mask_visib_path = _find_image(scene_dir / "mask_visib", mstem)
            info_list = infos.get(im_id)
            if isinstance(info_list, list) and gt_idx < len(info_list):
                v = (
                    info_list[gt_idx].get("visib_fract")
                    if isinstance(info_list[gt_idx], dict)
                    else None
                )
                if v is not None and float(v) >= 0:
                    visib = float(v)
        metas.append(
            ViewMeta(
                scene_dir, scene_id, im_id, rgb_path, depth_path, mask_path, mask_visib_path,
                K, depth_scale, T_cam_world, has_world, T_cam_obj, visib, obj_id,
            )
        )  # fmt: skip
    return metas


def _imread(path: Path, flags: int) -> np.ndarray:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise BopFormatError(f"{path}: unreadable or corrupt image")
    return img


def load_view(meta: ViewMeta, load_depth: bool = True) -> View:
    """Load the pixels of one image described by :func:`read_scene_meta`.

    Args:
        meta: the image's metadata.
        load_depth: read the depth map (when present).

    Returns:
        A ``View`` (depth in metres, masks bool, absent parts None).
    """
    bgr = _imread(meta.rgb_path, cv2.IMREAD_COLOR)
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    H, W = rgb.shape[:2]
    cx, cy = meta.K[0, 2], meta.K[1, 2]
    if not (0 <= cx < W and 0 <= cy < H):
        raise BopFormatError(
            f"{meta.rgb_path}: image size {W}x{H} does not match cam_K (principal point "
            f"({cx:.1f}, {cy:.1f}) outside the image); was the image resized without K?"
        )
    depth = None
    if load_depth and meta.depth_path is not None:
        raw = _imread(meta.depth_path, cv2.IMREAD_UNCHANGED)
        _check_size(meta.depth_path, raw, H, W)
        depth = (raw.astype(np.float32) * np.float32(meta.depth_scale / 1000.0)).astype(np.float32)
    masks = []
    for p in (meta.mask_path, meta.mask_visib_path):
        if p is None:
            masks.append(None)
            continue
        m = _imread(p, cv2.IMREAD_GRAYSCALE)
        _check_size(p, m, H, W)
        masks.append(m > 0)
    return View(
        rgb=rgb,
        K=meta.K.copy(),
        T_cam_world=meta.T_cam_world.copy(),
        depth=depth,
        mask=masks[0],
        mask_visib=masks[1],
        T_cam_obj=None if meta.T_cam_obj is None else meta.T_cam_obj.copy(),
        visib_fract=meta.visib_fract,
        scene_id=meta.scene_id,
        im_id=meta.im_id,
    )


def _check_size(path: Path, img: np.ndarray, H: int, W: int) -> None:
    if img.shape[:2] != (H, W):
        raise BopFormatError(f"{path}: size {img.shape[1]}x{img.shape[0]} differs from rgb {W}x{H}")


def read_scene(
    scene_dir: Path | str, obj_id: int | None = None, load_depth: bool = True
) -> list[View]:
    """Read every image of a BOP scene folder into ``View``s.

    Args:
        scene_dir: a BOP scene folder (rendered by this project or any BOP dataset).
        obj_id: object to select (needed when ``scene_gt.json`` holds several objects).
        load_depth: read depth maps (when present).

    Returns:
        Views sorted by image id; ``T_cam_world`` is identity where the JSON has no
        ``cam_R_w2c`` (use :func:`relative_pose_from_objects` for pairs then).
    """
    return [load_view(m, load_depth) for m in read_scene_meta(scene_dir, obj_id)]


def relative_pose_from_objects(view_a: View, view_b: View) -> np.ndarray:
    """``T_b_a`` of a static scene from one object's pose in both views.

    ``T_b_a = T_b_obj @ inv(T_a_obj)`` (the LM-O README's relation for a moving camera).

    Args:
        view_a: a view with ``T_cam_obj``.
        view_b: another view of the same static scene with ``T_cam_obj`` of the same object.

    Returns:
        (4, 4) float64 transform from camera a to camera b, metres.
    """
    for name, v in (("view_a", view_a), ("view_b", view_b)):
        if v.T_cam_obj is None:
            raise ValueError(f"{name}: expected T_cam_obj (the object's pose), got None")
    return np.asarray(view_b.T_cam_obj, np.float64) @ invert_transform(
        np.asarray(view_a.T_cam_obj, np.float64)
    )


# ----------------------------------------------------------------------------- results CSV


RENDER_INFO = "render_info.json"
"""File in a rendered split folder recording how it was rendered (seeds, settings)."""


def results_filename(method: str, dataset: str, split: str) -> str:
    """BOP results file name ``{method}_{dataset}-{split}.csv`` that the toolkit parses.

    The BOP toolkit splits the name at ``_`` (method, then the rest) and the rest at ``-``
    (dataset, split, optional split type), so a method or dataset name must hold neither
    character. A split folder ``test_occluded`` is BOP split ``test`` with split type
    ``occluded`` and is written ``test-occluded`` (the toolkit reads it back as the folder
    ``test_occluded``).

    Args:
        method: method name, letters and digits only (e.g. ``ours``, ``latefusionsvd``).
        dataset: dataset name without ``_`` or ``-`` (e.g. ``lmo``, ``mug``).
        split: split folder name, ``test`` or ``{split}_{type}`` (e.g. ``test_occluded``).

    Returns:
        The file name.

    Example:
        >>> results_filename("ours", "lmo", "test_occluded")
        'ours_lmo-test-occluded.csv'
    """
    for name, value in (("method", method), ("dataset", dataset)):
        if not value or not value.isalnum():
            raise ValueError(
                f"{name}: expected letters and digits only (BOP splits file names at '_' and "
                f"'-'), got {value!r}"
            )
    parts = split.split("_")
    if not split or len(parts) > 2 or not all(p.isalnum() for p in parts):
        raise ValueError(
            f"split: expected 'split' or 'split_type' (letters and digits), got {split!r}"
        )
    return f"{method}_{dataset}-{'-'.join(parts)}.csv"


def bop_dataset_name(root: Path | str) -> str:
    """A BOP-parsable dataset name for a dataset root: its folder name without ``-``/``_``.

    Example:
        >>> bop_dataset_name("data/lmo-ape")
        'lmoape'
    """
    name = "".join(c for c in Path(root).name if c.isalnum())
    if not name:
        raise ValueError(f"root: cannot derive a dataset name from {str(root)!r}")
    return name


def per_image_times(rows: Iterable[ResultRow]) -> list[ResultRow]:
    """Rows with ``time_s`` replaced by the total time of their image (as BOP requires).

    BOP wants one time per image: the time to estimate the poses of all objects in it. Rows
    of one ``(scene_id, im_id)`` get the sum of their ``time_s``; a negative (unknown) time
    makes the image's time -1.

    Args:
        rows: estimates, each timed on its own.

    Returns:
        The rows in the same order, with per-image times.
    """
    rows = list(rows)
    total: dict[tuple[int, int], float] = {}
    for r in rows:
        key = (int(r.scene_id), int(r.im_id))
        t = float(r.time_s)
        total[key] = -1.0 if t < 0 or total.get(key, 0.0) < 0 else total.get(key, 0.0) + t
    return [r._replace(time_s=total[(int(r.scene_id), int(r.im_id))]) for r in rows]


def write_results_csv(path: Path | str, rows: Iterable[ResultRow]) -> int:
    """Write pose estimates as a BOP results CSV (``scene_id,im_id,obj_id,score,R,t,time``).

    ``R`` is written row-wise, space separated; ``t`` in millimetres, space separated; one
    time per image (pass rows through :func:`per_image_times` first), which is what the
    toolkit's ``check_bop_results`` checks. Name the file with :func:`results_filename`.

    Args:
        path: output file (written atomically).
        rows: the estimates; ``R`` (3, 3), ``t`` (3,) metres.

    Returns:
        The number of rows written.

    Raises:
        ValueError: on a non-finite pose or two times for one image.
    """
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    times: dict[tuple[int, int], float] = {}
    for k, r in enumerate(rows):
        R = np.asarray(r.R, np.float64)
        t = np.asarray(r.t, np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"rows[{k}].R: expected finite (3, 3), got shape {R.shape}")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"rows[{k}].t: expected finite (3,) metres, got shape {t.shape}")
        key = (int(r.scene_id), int(r.im_id))
        t_im = times.setdefault(key, float(r.time_s))
        if abs(t_im - float(r.time_s)) > 1e-3:  # the toolkit's tolerance
            raise ValueError(
                f"rows[{k}].time_s: expected one time per image (BOP), got {r.time_s} and "
                f"{t_im} for scene {key[0]} image {key[1]} (use per_image_times)"
            )
        R_s = " ".join(f"{x:.9g}" for x in R.reshape(-1))
        t_s = " ".join(f"{x:.9g}" for x in t * 1000.0)
        lines.append(
            f"{int(r.scene_id)},{int(r.im_id)},{int(r.obj_id)},{float(r.score):.9g},"
            f"{R_s},{t_s},{float(r.time_s):.6g}"
        )
    _atomic_write_bytes(Path(path), ("\n".join(lines) + "\n").encode())
    return len(lines) - 1


def read_results_csv(path: Path | str) -> list[ResultRow]:
    """Read a BOP results CSV (inverse of :func:`write_results_csv`; ``t`` back in metres)."""
    path = Path(path)
    rows = []
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
        if header != "scene_id,im_id,obj_id,score,R,t,time":
            raise BopFormatError(f"{path}: unexpected header {header!r}")
        for n, line in enumerate(f, start=2):
            if not line.strip():
                continue
            try:
                s, i, o, score, R, t, time_s = line.strip().split(",")
                R_a = np.array(R.split(), float).reshape(3, 3)
                t_a = np.array(t.split(), float).reshape(3) / 1000.0
                rows.append(
                    ResultRow(int(s), int(i), int(o), float(score), R_a, t_a, float(time_s))
                )
            except ValueError as e:
                raise BopFormatError(f"{path}: line {n}: {e}") from e
    return rows
