"""A tiny synthetic BOP dataset (no MuJoCo): a coloured box rendered by painter's algorithm.

Used by the training and evaluation tests: ``make_tiny_bop(root)`` writes
``root/train`` (scenes 0..n_train-1), ``root/test`` and ``root/models`` for object ``OBJ_ID``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import trimesh

from estimator import bop
from estimator.geometry import invert_transform
from estimator.objects import ObjectModel
from estimator.types import View

OBJ_ID = 3
WIDTH, HEIGHT = 80, 60


def tiny_object() -> ObjectModel:
    mesh = trimesh.creation.box(extents=(0.12, 0.07, 0.04))
    mesh.apply_translation((0.01, 0.0, 0.02))
    return ObjectModel.from_mesh(mesh, name="tinybox", obj_id=OBJ_ID)


def _look_at(eye, target):
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], 1)
    T[:3, 3] = eye
    return T  # T_world_cam, OpenCV frame


def render(obj: ObjectModel, T_cam_obj: np.ndarray, K: np.ndarray, rng) -> tuple:
    bg = rng.integers(40, 90, 3)
    rgb = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    rgb[:] = bg
    verts = obj.mesh.vertices @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    uv = verts @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    faces = obj.mesh.faces
    normals = obj.mesh.face_normals @ T_cam_obj[:3, :3].T
    depth = verts[faces].mean(1)[:, 2]
    mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    for f in np.argsort(-depth):
        if normals[f] @ verts[faces[f]].mean(0) >= 0:
            continue  # back face
        n = obj.mesh.face_normals[f]
        colour = (np.abs(n) * 180 + 60).astype(int).tolist()
        pts = np.round(uv[faces[f]] * 4).astype(np.int32)  # 2 fractional bits
        cv2.fillConvexPoly(rgb, pts, colour, lineType=cv2.LINE_8, shift=2)
        cv2.fillConvexPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=2)
    return rgb, mask.astype(bool)


def make_views(obj, n_views: int, seed: int, occlude: bool = False) -> list[View]:
    rng = np.random.default_rng(seed)
    f = 70.0
    K = np.array([[f, 0, (WIDTH - 1) / 2], [0, f, (HEIGHT - 1) / 2], [0, 0, 1.0]])
    az0 = rng.uniform(0, 2 * np.pi)
    views = []
    for i in range(n_views):
        az = az0 + 0.25 * i
        el = np.deg2rad(40 + 5 * np.sin(i))
        dist = 0.45 + 0.05 * rng.uniform()
        eye = dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        T_world_cam = _look_at(eye, np.array([0.01, 0.0, 0.02]) + rng.normal(0, 0.01, 3))
        T_cam_world = invert_transform(T_world_cam)
        rgb, mask = render(obj, T_cam_world, K, rng)
        visib = mask.copy()
        if occlude:
            w = int(rng.integers(5, 25))
            visib[:, WIDTH // 2 : WIDTH // 2 + w] = False
            rgb[:, WIDTH // 2 : WIDTH // 2 + w] = (200, 40, 40)
        vf = float(visib.sum() / max(1, mask.sum()))
        views.append(
            View(
                rgb=rgb,
                K=K,
                T_cam_world=T_cam_world,
                mask=mask,
                mask_visib=visib,
                T_cam_obj=T_cam_world.copy(),
                visib_fract=vf,
                im_id=i,
            )
        )
    return views


def make_tiny_bop(root: Path, n_train: int = 4, n_test: int = 1, n_views: int = 5) -> Path:
    root = Path(root)
    obj = tiny_object()
    bop.write_models(root / "models", [obj])
    for s in range(n_train):
        bop.write_scene(root / "train", s, make_views(obj, n_views, seed=100 + s), OBJ_ID)
    for s in range(n_test):
        bop.write_scene(root / "test", s, make_views(obj, n_views, seed=900 + s), OBJ_ID)
        bop.write_scene(root / "occluded", s, make_views(obj, n_views, 950 + s, True), OBJ_ID)
    return root
