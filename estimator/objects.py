"""Object models: mesh (metres), model points, FPS keypoints, diameter, symmetries, render parts.

An ``ObjectModel`` holds everything the estimator, the metrics and the MuJoCo scene need to
know about one rigid object. It is built from a trimesh mesh (``from_mesh``), a mesh file with
explicit units (``from_file``) or a BOP ``models`` folder (``from_bop``). This module does not
import MuJoCo: the scene turns ``visual_parts`` and ``collision_parts`` into MuJoCo meshes.

Conventions: object frame as in the source (BOP: the model's own frame), metres; symmetry
transforms ``T_obj_obj`` (4, 4) map the model onto itself, identity first.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per unit for the ``units`` argument of ``ObjectModel.from_file``."""

NUM_MODEL_POINTS = 1500
"""Default number of surface points sampled for the metrics."""

NUM_FPS_KEYPOINTS = 8
"""Keypoints found by farthest-point sampling; the bbox centre is appended as the ninth."""

MAX_HULL_VERTICES = 200
"""Most vertices kept in one convex collision piece (MuJoCo limits hull sizes in some builds)."""

PLAUSIBLE_DIAMETER_M = (0.01, 5.0)
"""Diameters (metres) outside this range make ``from_file`` warn about the units."""

LMO_NAMES = {
    1: "ape",
    5: "can",
    6: "cat",
    8: "driller",
    9: "duck",
    10: "eggbox",
    11: "glue",
    12: "holepuncher",
}
"""Names of the eight LM-O objects by BOP id (the rest of LineMOD is named ``obj_XXXXXX``)."""

LMO_DIR_ENV = "STEREOPOSE_LMO_DIR"


@dataclass(frozen=True, eq=False)
class VisualPart:
    """One renderable piece of an object with a single colour.

    Attributes:
        vertices: (V, 3) float64 vertices, object frame, metres.
        faces: (F, 3) int32 vertex indices into ``vertices``.
        rgba: (4,) float64 colour in [0, 1].
    """

    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A rigid object: mesh in metres plus what pose estimation and rendering need.

    Build it with ``from_mesh``, ``from_file`` or ``from_bop`` rather than directly. The
    arrays are read-only (models are cached and shared).

    Attributes:
        name: Human-readable name (``"mug"``, ``"ape"``, ...).
        obj_id: BOP object id; 0 for built-ins unless given.
        mesh: Triangle mesh, object frame, metres (origin as in the source).
        points: (M, 3) float64 surface points for the metrics, object frame, metres;
            deterministic (fixed seed).
        keypoints: (9, 3) float64 keypoints, object frame, metres: 8 by farthest-point
            sampling on the surface, then the bounding-box centre (last).
        diameter: Largest distance between two points of the object, metres.
        symmetries: (S, 4, 4) float64 discrete symmetry transforms ``T_obj_obj``, identity
            first (S = 1 for an object without symmetry).
        is_symmetric: Whether ADD-S (not ADD) is the object's metric.
        visual_parts: Single-colour pieces that together cover every face of ``mesh``.
        collision_parts: Convex pieces' vertices, each (V_i, 3) float64, object frame, metres,
            V_i <= ``MAX_HULL_VERTICES``.
    """

    name: str
    obj_id: int
    mesh: trimesh.Trimesh
    points: np.ndarray
    keypoints: np.ndarray
    diameter: float
    symmetries: np.ndarray
    is_symmetric: bool
    visual_parts: list[VisualPart]
    collision_parts: list[np.ndarray]

    @property
    def center(self) -> np.ndarray:
        """(3,) bounding-box centre, object frame, metres (= ``keypoints[-1]``)."""
        return self.keypoints[-1]

    @property
    def extents(self) -> np.ndarray:
        """(3,) axis-aligned bounding-box side lengths, metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"ObjectModel(name={self.name!r}, obj_id={self.obj_id}, "
            f"diameter={self.diameter:.4f} m, faces={len(self.mesh.faces)}, "
            f"symmetries={len(self.symmetries)}, parts={len(self.visual_parts)})"
        )

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        name: str,
        obj_id: int = 0,
        rgba: np.ndarray | tuple[float, ...] | None = None,
        symmetries: np.ndarray | None = None,
        is_symmetric: bool | None = None,
        diameter: float | None = None,
        visual_parts: list[VisualPart] | None = None,
        collision_parts: list[np.ndarray] | None = None,
        num_points: int = NUM_MODEL_POINTS,
        num_colors: int = 8,
        seed: int = 0,
    ) -> ObjectModel:
        """Build a model from a mesh already in metres.

        Args:
            mesh: Triangle mesh, object frame, metres. Copied, not modified.
            name: Object name.
            obj_id: BOP object id (0 for built-ins).
            rgba: (4,) colour in [0, 1] for a one-part visual when ``visual_parts`` is None
                and the mesh has no vertex colours (default: light grey).
            symmetries: (S, 4, 4) symmetry transforms ``T_obj_obj`` (translation in metres);
                identity is put first if missing. Default: identity only.
            is_symmetric: Whether to use ADD-S; default: ``len(symmetries) > 1``.
            diameter: Diameter in metres; default: the largest distance between hull vertices.
            visual_parts: Render pieces; default: the mesh's vertex (or face, or texture)
                colours quantised into at most ``num_colors`` parts, else one part in ``rgba``.
            collision_parts: Convex pieces' vertices (V_i, 3), metres; default: the convex
                hull of the whole mesh. Pieces over ``MAX_HULL_VERTICES`` vertices are reduced.
            num_points: Number of surface points M sampled for ``points``.
            num_colors: Most colours the vertex colours are quantised into.
            seed: Seed of the surface sampling and the colour quantisation.

        Returns:
            The object model.

        Raises:
            ValueError: On an empty mesh or a bad argument shape.
        """
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise ValueError(f"mesh of {name!r}: expected a mesh with faces, got 0 faces")
        if not np.all(np.isfinite(mesh.vertices)):
            bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
            raise ValueError(f"mesh of {name!r}: expected finite vertices, got {bad} non-finite")
        if num_points < NUM_FPS_KEYPOINTS:
            raise ValueError(f"num_points: expected >= {NUM_FPS_KEYPOINTS}, got {num_points}")
        mesh = mesh.copy()
        if mesh.is_watertight and mesh.volume < 0.0:  # inside-out: every face wound backwards
            mesh.invert()
            warnings.warn(
                f"mesh of {name!r} is inside-out (negative volume); its faces were flipped",
                UserWarning,
                stacklevel=2,
            )

        points = sample_surface_points(mesh, num_points, seed=seed)
        center = np.asarray(mesh.bounds.mean(axis=0), dtype=np.float64)
        fps = farthest_point_sampling(points, NUM_FPS_KEYPOINTS, start_from=center)
        keypoints = np.concatenate([points[fps], center[None]], axis=0)

        if diameter is None:
            diameter = mesh_diameter(mesh)
        if not (math.isfinite(diameter) and diameter > 0):
            raise ValueError(f"diameter: expected a positive finite value, got {diameter}")

        symmetries = _normalise_symmetries(symmetries)
        if is_symmetric is None:
            is_symmetric = len(symmetries) > 1

        if visual_parts is None:
            if _face_colors(mesh) is not None:
                visual_parts = quantise_vertex_colors(mesh, num_colors, seed=seed)
            else:
                color = _check_rgba(rgba if rgba is not None else (0.7, 0.7, 0.7, 1.0))
                visual_parts = [_visual_part(mesh.vertices, mesh.faces, color)]
        if collision_parts is None:
            collision_parts = [mesh.vertices]
        collision_parts = [convex_piece(np.asarray(p, dtype=np.float64)) for p in collision_parts]

        return cls(
            name=str(name),
            obj_id=int(obj_id),
            mesh=mesh,
            points=_readonly(points),
            keypoints=_readonly(keypoints),
            diameter=float(diameter),
            symmetries=_readonly(symmetries),
            is_symmetric=bool(is_symmetric),
            visual_parts=list(visual_parts),
            collision_parts=[_readonly(p) for p in collision_parts],
        )

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike,
        units: Literal["m", "mm", "cm"],
        name: str | None = None,
        obj_id: int = 0,
        **kwargs,
    ) -> ObjectModel:
        """Load a mesh file (PLY, OBJ, STL, GLB, ...) with its units given explicitly.

        Args:
            path: Mesh file; several meshes in one file (GLB scene) are merged.
            units: Length unit of the file's coordinates: ``"m"``, ``"cm"`` or ``"mm"``
                (BOP models are in ``"mm"``). Never guessed; an implausible size warns.
            name: Object name; default: the file's stem.
            obj_id: BOP object id.
            **kwargs: Passed on to ``from_mesh`` (``symmetries``, ``diameter`` in metres, ...).

        Returns:
            The object model, in metres.

        Raises:
            FileNotFoundError: When ``path`` does not exist.
            ValueError: On unknown ``units``, an unreadable file or a mesh without faces.

        Warns:
            UserWarning: When the diameter in metres is outside ``PLAUSIBLE_DIAMETER_M``.
        """
        path = Path(path)
        if units not in UNIT_SCALES:
            raise ValueError(f"units: expected one of {sorted(UNIT_SCALES)}, got {units!r}")
        if not path.is_file():
            raise FileNotFoundError(f"mesh file not found: {path}")
        mesh = _load_mesh(path)
        mesh.apply_scale(UNIT_SCALES[units])
        if kwargs.get("diameter") is None:
            kwargs["diameter"] = mesh_diameter(mesh)
        _warn_implausible_size(path, kwargs["diameter"], units)
        return cls.from_mesh(mesh, name=name or path.stem, obj_id=obj_id, **kwargs)

    @classmethod
    def from_bop(cls, models_dir: str | os.PathLike, obj_id: int) -> ObjectModel:
        """Load object ``obj_id`` of a BOP ``models`` folder (``obj_XXXXXX.ply``, mm).

        Reads ``models_info.json`` for the diameter and the symmetries: ``symmetries_discrete``
        (4x4 row-wise, translation in mm) are used as given; ``symmetries_continuous`` are
        discretised into 36 rotations about their axis (combined with the discrete ones).
        Results are cached per (folder, id); the returned model is shared.

        Args:
            models_dir: The BOP ``models`` folder.
            obj_id: BOP object id.

        Returns:
            The object model in metres, named after LM-O where the id is an LM-O object.

        Raises:
            FileNotFoundError: When the folder, ``models_info.json`` or the PLY is missing.
            ValueError: When ``obj_id`` is not in ``models_info.json`` or the file is corrupt.
        """
        return _from_bop_cached(str(Path(models_dir).resolve()), int(obj_id))


# ---------------------------------------------------------------------- BOP loading


@functools.lru_cache(maxsize=32)
def _from_bop_cached(models_dir: str, obj_id: int) -> ObjectModel:
    root = Path(models_dir)
    info_path = root / "models_info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"models_info.json not found in BOP models folder {root}")
    try:
        infos = json.loads(info_path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{info_path}: not valid JSON ({err})") from err
    if str(obj_id) not in infos:
        raise ValueError(
            f"obj_id: {obj_id} not in {info_path} (ids: {sorted(int(k) for k in infos)})"
        )
    info = infos[str(obj_id)]
    ply = root / f"obj_{obj_id:06d}.ply"
    if not ply.is_file():
        raise FileNotFoundError(f"mesh file not found: {ply}")
    symmetries = bop_symmetries(info)
    diameter = float(info["diameter"]) * UNIT_SCALES["mm"] if "diameter" in info else None
    # our writer stores the name (bop.write_models); real BOP folders have none: LM-O's names
    name = str(info.get("name") or LMO_NAMES.get(obj_id, f"obj_{obj_id:06d}"))
    mesh = _load_mesh(ply)
    mesh.apply_scale(UNIT_SCALES["mm"])
    return ObjectModel.from_mesh(
        mesh, name=name, obj_id=obj_id, symmetries=symmetries, diameter=diameter
    )


def bop_symmetries(info: dict, continuous_steps: int = 36) -> np.ndarray:
    """Symmetry transforms of one ``models_info.json`` entry, in metres.

    Args:
        info: The object's entry (``symmetries_discrete``: list of 16 numbers, row-wise 4x4,
            translation in mm; ``symmetries_continuous``: list of {"axis", "offset" (mm)}).
        continuous_steps: Rotations a continuous symmetry is discretised into.

    Returns:
        (S, 4, 4) float64 transforms ``T_obj_obj``, identity first, translation in metres.
    """
    discrete = [np.eye(4)]
    for values in info.get("symmetries_discrete", []):
        T = np.asarray(values, dtype=np.float64).reshape(4, 4).copy()
        T[:3, 3] *= UNIT_SCALES["mm"]
        discrete.append(T)
    continuous = [np.eye(4)]  # BOP objects have at most one continuous symmetry
    for sym in info.get("symmetries_continuous", []):
        axis = np.asarray(sym["axis"], dtype=np.float64)
        offset = np.asarray(sym.get("offset", [0, 0, 0]), dtype=np.float64) * UNIT_SCALES["mm"]
        continuous = list(rotations_about_axis(axis, continuous_steps, offset))
    out = [c @ d for d in discrete for c in continuous]
    return np.stack(out)


def rotations_about_axis(
    axis: np.ndarray, steps: int, point: np.ndarray | None = None
) -> np.ndarray:
    """``steps`` rotations by multiples of 2*pi/steps about an axis through a point.

    Args:
        axis: (3,) axis direction (normalised here).
        steps: Number of rotations (the first is the identity).
        point: (3,) a point on the axis, object frame, metres; default: the origin.

    Returns:
        (steps, 4, 4) float64 transforms.
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    point = np.zeros(3) if point is None else np.asarray(point, dtype=np.float64)
    angles = 2.0 * np.pi * np.arange(steps) / steps
    R = Rotation.from_rotvec(angles[:, None] * axis[None]).as_matrix()  # (S, 3, 3)
    T = np.tile(np.eye(4), (steps, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = point - R @ point
    return T


# ---------------------------------------------------------------------- pure helpers


def sample_surface_points(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> np.ndarray:
    """Deterministic area-weighted samples on a mesh surface.

    Args:
        mesh: Triangle mesh, metres.
        count: Number of points M.
        seed: Random seed.

    Returns:
        (M, 3) float64 points on the surface, object frame, metres.
    """
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points, dtype=np.float64)


def farthest_point_sampling(
    points: np.ndarray, count: int, start_from: np.ndarray | None = None
) -> np.ndarray:
    """Indices of ``count`` points chosen greedily, each farthest from those already chosen.

    Args:
        points: (M, 3) candidate points.
        count: Number of points to choose (<= M).
        start_from: (3,) the first choice is the point farthest from this one (default: the
            centroid of ``points``).

    Returns:
        (count,) int64 indices into ``points``; deterministic.
    """
    points = np.asarray(points, dtype=np.float64)
    if count > len(points):
        raise ValueError(f"count: expected <= {len(points)} points, got {count}")
    start = points.mean(axis=0) if start_from is None else np.asarray(start_from, np.float64)
    dist = np.linalg.norm(points - start, axis=1)
    chosen = [int(np.argmax(dist))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.asarray(chosen, dtype=np.int64)


def mesh_diameter(mesh: trimesh.Trimesh, exact_max_vertices: int = 3000) -> float:
    """Largest distance between two vertices (computed on the convex hull), metres.

    Exact (all pairs) when the hull has at most ``exact_max_vertices`` vertices. Larger hulls
    (fine meshes of round objects, e.g. 1e6 faces) would need V^2 / 2 distances (100 GB for
    a 1.3M-face sphere), so the pairwise maximum is then taken over the extreme vertices along
    500 evenly spread directions: a lower bound within 0.5% of the true diameter (any
    direction is within ~0.1 rad of a sampled one), in bounded memory.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    try:
        vertices = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)
    except Exception:  # noqa: BLE001 - degenerate (flat) meshes have no 3D hull
        pass
    from scipy.spatial.distance import pdist

    if len(vertices) > exact_max_vertices:
        n = 500  # Fibonacci sphere of directions
        k = np.arange(n) + 0.5
        z = 1.0 - 2.0 * k / n
        phi = np.pi * (1.0 + 5.0**0.5) * k
        r = np.sqrt(1.0 - z**2)
        dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1).astype(np.float32)
        v32 = (vertices - vertices.mean(axis=0)).astype(np.float32)  # (V, 3)
        extreme = []
        for s in range(0, len(v32), 16384):  # (n, 16384) float32 = 33 MB at a time
            proj = dirs @ v32[s : s + 16384].T  # (n, c)
            extreme += [s + proj.argmax(axis=1), s + proj.argmin(axis=1)]
        # the chunk winners, then the vertices extreme over all chunks among them
        cand = np.unique(np.concatenate(extreme))  # (<= 2 n chunks,)
        proj = dirs @ v32[cand].T  # (n, C)
        vertices = vertices[np.unique(np.concatenate([cand[proj.argmax(1)], cand[proj.argmin(1)]]))]
    return float(pdist(vertices).max()) if len(vertices) > 1 else 0.0


def distance_to_surface(mesh: trimesh.Trimesh, points: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Exact distance from points to a mesh surface (no rtree needed, unlike trimesh's).

    Each point is tested exactly against the triangles whose bounding sphere (around the
    centroid) could contain a closer point than the best upper bound, so the result is exact.

    Args:
        mesh: Triangle mesh, metres.
        points: (N, 3) points, same frame, metres.
        chunk: Points processed at once (memory: chunk x F floats).

    Returns:
        (N,) float64 distances, metres.
    """
    from scipy.spatial.distance import cdist

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    triangles = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
    centroids = triangles.mean(axis=1)  # (F, 3)
    radii = np.linalg.norm(triangles - centroids[:, None], axis=2).max(axis=1)  # (F,)
    out = np.full(len(points), np.inf)
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk]
        dc = cdist(p, centroids)  # (n, F)
        upper = (dc + radii).min(axis=1)  # every triangle point is within dc + r
        pi, fi = np.nonzero(dc - radii <= upper[:, None])
        closest = trimesh.triangles.closest_point(triangles[fi], p[pi])
        np.minimum.at(out, s + pi, np.linalg.norm(closest - p[pi], axis=1))
    return out


def convex_piece(vertices: np.ndarray, max_vertices: int = MAX_HULL_VERTICES) -> np.ndarray:
    """Vertices of a convex collision piece with at most ``max_vertices`` vertices.

    The convex hull of ``vertices``; where it has more than ``max_vertices`` vertices, the
    hull of a farthest-point subset of them (an inner approximation, within a few mm for
    tabletop objects).

    Args:
        vertices: (V, 3) points, object frame, metres.
        max_vertices: Most vertices returned.

    Returns:
        (V', 3) float64 hull vertices, V' <= max_vertices.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise ValueError(f"collision part: expected (V>=4, 3) vertices, got {vertices.shape}")
    sv = np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False)  # (3,)
    if sv[2] <= 1e-6 * sv[0]:
        raise ValueError(
            "collision part: expected vertices spanning a volume, got a flat (planar or "
            f"collinear) set; singular values {sv}. Give collision_parts explicitly"
        )
    hull = trimesh.convex.convex_hull(vertices).vertices
    if len(hull) > max_vertices:
        subset = hull[farthest_point_sampling(hull, max_vertices)]
        hull = trimesh.convex.convex_hull(subset).vertices
    return np.asarray(hull, dtype=np.float64)


def quantise_vertex_colors(
    mesh: trimesh.Trimesh, num_colors: int = 8, seed: int = 0, iterations: int = 20
) -> list[VisualPart]:
    """Split a coloured mesh into single-colour parts (k-means on face colours).

    A face's colour is the mean of its vertices' RGB colours (or the face colour, or the
    texture sampled at the vertices); the faces are clustered into at
    most ``num_colors`` colours with a fixed-seed k-means (k-means++ initialisation) and one
    ``VisualPart`` is made per non-empty cluster, coloured by the cluster's mean.

    Args:
        mesh: Mesh with vertex colours, face colours or a texture, metres.
        num_colors: Most parts returned.
        seed: Seed of the k-means initialisation.
        iterations: Lloyd iterations.

    Returns:
        Parts that together cover every face exactly once, largest first.
    """
    face_rgb = _face_colors(mesh)  # (F, 3)
    if face_rgb is None:
        raise ValueError(f"mesh: expected vertex, face or texture colours, got {mesh.visual.kind}")
    labels, centres = kmeans(face_rgb, num_colors, seed=seed, iterations=iterations)
    parts = []
    for k in np.argsort(-np.bincount(labels, minlength=len(centres))):
        faces = mesh.faces[labels == k]
        if len(faces) == 0:
            continue
        color = np.concatenate([face_rgb[labels == k].mean(axis=0), [1.0]])
        parts.append(_visual_part(mesh.vertices, faces, color))
    return parts


def kmeans(
    x: np.ndarray, k: int, seed: int = 0, iterations: int = 20
) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic k-means (k-means++ initialisation, Lloyd iterations).

    Args:
        x: (N, D) samples.
        k: Number of clusters (reduced to the number of distinct samples if fewer).
        seed: Seed of the initialisation.
        iterations: Lloyd iterations.

    Returns:
        labels (N,) int64 in [0, k'), centres (k', D).
    """
    x = np.asarray(x, dtype=np.float64)
    k = int(min(k, len(np.unique(x, axis=0))))
    rng = np.random.default_rng(seed)
    centres = [x[rng.integers(len(x))]]
    d2 = ((x - centres[0]) ** 2).sum(axis=1)
    for _ in range(k - 1):
        centres.append(x[rng.choice(len(x), p=d2 / d2.sum())])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(axis=1))
    c = np.stack(centres)
    for _ in range(iterations):
        labels = ((x[:, None] - c[None]) ** 2).sum(axis=2).argmin(axis=1)
        for j in range(k):
            members = x[labels == j]
            if len(members):
                c[j] = members.mean(axis=0)
    labels = ((x[:, None] - c[None]) ** 2).sum(axis=2).argmin(axis=1)
    return labels.astype(np.int64), c


def default_lmo_dir() -> Path | None:
    """The LM-O data folder (with ``models/``), or None where it is absent.

    Looks at ``$STEREOPOSE_LMO_DIR`` first, then ``../shared/data/lmo`` next to the repository.
    (For scripts and tests; library functions take the folder as an argument.)
    """
    candidates = []
    if os.environ.get(LMO_DIR_ENV):
        candidates.append(Path(os.environ[LMO_DIR_ENV]))
    candidates.append(Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo")
    for path in candidates:
        if (path / "models" / "models_info.json").is_file():
            return path.resolve()
    return None


# ---------------------------------------------------------------------- private


def _load_mesh(path: Path) -> trimesh.Trimesh:
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as err:  # trimesh raises many types for corrupt files
        raise ValueError(f"could not read mesh file {path}: {err}") from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path}: expected a mesh with faces, got 0 faces")
    return mesh


def _warn_implausible_size(path: Path, diameter: float, units: str) -> None:
    low, high = PLAUSIBLE_DIAMETER_M
    if low <= diameter <= high:
        return
    raw = diameter / UNIT_SCALES[units]
    # suggest a unit that makes the size plausible, the one closest to a tabletop size (~15 cm)
    plausible = [u for u in UNIT_SCALES if u != units and low <= raw * UNIT_SCALES[u] <= high]
    hint = ""
    if plausible:
        best = min(plausible, key=lambda u: abs(math.log(raw * UNIT_SCALES[u] / 0.15)))
        hint = f"; did you mean units={best!r}?"
    warnings.warn(
        f"mesh {path}: diameter {diameter:.4g} m with units={units!r} is implausible for an "
        f"object (expected {low}-{high} m){hint}",
        UserWarning,
        stacklevel=3,
    )


def _face_colors(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """(F, 3) float64 RGB in [0, 1] per face, or None where the mesh carries no colours."""
    visual = mesh.visual
    if visual.kind == "texture":
        try:
            visual = visual.to_color()  # samples the texture at the UV of every vertex
        except (AttributeError, ValueError, IndexError):
            return None
    if visual.kind == "vertex":
        rgb = np.asarray(visual.vertex_colors, dtype=np.float64)
        if len(rgb) == len(mesh.vertices):
            return rgb[:, :3][mesh.faces].mean(axis=1) / 255.0
    if visual.kind == "face":
        rgb = np.asarray(visual.face_colors, dtype=np.float64)
        if len(rgb) == len(mesh.faces):
            return rgb[:, :3] / 255.0
    return None


def _visual_part(vertices: np.ndarray, faces: np.ndarray, rgba: np.ndarray) -> VisualPart:
    """A part with only the vertices its faces use, re-indexed."""
    used, inverse = np.unique(np.asarray(faces).ravel(), return_inverse=True)
    return VisualPart(
        vertices=_readonly(np.asarray(vertices, dtype=np.float64)[used]),
        faces=_readonly(inverse.reshape(-1, 3).astype(np.int32)),
        rgba=_readonly(_check_rgba(rgba)),
    )


def _check_rgba(rgba) -> np.ndarray:
    rgba = np.asarray(rgba, dtype=np.float64).ravel()
    if rgba.shape == (3,):
        rgba = np.concatenate([rgba, [1.0]])
    if rgba.shape != (4,) or rgba.min() < 0 or rgba.max() > 1:
        raise ValueError(f"rgba: expected (4,) values in [0, 1], got {rgba}")
    return rgba


def _normalise_symmetries(symmetries: np.ndarray | None) -> np.ndarray:
    if symmetries is None:
        return np.eye(4)[None].copy()
    sym = np.asarray(symmetries, dtype=np.float64)
    if sym.ndim != 3 or sym.shape[1:] != (4, 4) or len(sym) == 0:
        raise ValueError(f"symmetries: expected (S, 4, 4), got {sym.shape}")
    R = sym[:, :3, :3]
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max()
    if err > 1e-3 or np.any(np.linalg.det(R) < 0):
        raise ValueError(f"symmetries: expected rigid transforms (rotation error {err:.2g})")
    is_identity = np.abs(sym - np.eye(4)).reshape(len(sym), -1).max(axis=1) < 1e-9
    sym = sym[~is_identity]
    return np.concatenate([np.eye(4)[None], sym], axis=0)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a
