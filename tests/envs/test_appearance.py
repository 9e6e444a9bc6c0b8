"""Vertex colours baked into a UV texture (envs/appearance.py) and drawn by MuJoCo."""

import numpy as np
import pytest
import trimesh

from envs.appearance import bake_vertex_colors, morton_order, vertex_colour_errors
from estimator.objects import ObjectModel


def _bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample (H, W, 3) at texture coordinates (N, 2) as OpenGL does (pixel centres at +0.5)."""
    h, w, _ = image.shape
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    im = image.astype(np.float64)

    def at(yy, xx):
        return im[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]

    top = at(y0, x0) * (1 - fx) + at(y0, x0 + 1) * fx
    bottom = at(y0 + 1, x0) * (1 - fx) + at(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bottom * fy


def _colourful_sphere(subdivisions: int = 4) -> trimesh.Trimesh:
    """A 5 cm sphere whose colour varies smoothly and strongly with position."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.05)
    v = np.asarray(s.vertices)
    rgb = 0.5 + 0.5 * np.stack(
        [np.sin(60 * v[:, 0]), np.cos(50 * v[:, 1]), np.sin(40 * v[:, 2] + 1)], 1
    )
    colors = np.concatenate([np.round(255 * rgb), np.full((len(v), 1), 255)], 1)
    return trimesh.Trimesh(v, s.faces, vertex_colors=colors.astype(np.uint8), process=False)


@pytest.mark.parametrize("odd", [False, True])
def test_atlas_gives_each_face_its_interpolated_vertex_colours(odd):
    mesh = _colourful_sphere(3)
    faces = np.asarray(mesh.faces)[: len(mesh.faces) - int(odd)]
    colors = np.asarray(mesh.visual.vertex_colors)
    baked = bake_vertex_colors(mesh.vertices, faces, colors)
    tc = baked.texcoords[baked.face_texcoords]  # (F, 3, 2)
    rng = np.random.default_rng(0)
    w = rng.dirichlet((2.0, 2.0, 2.0), size=len(faces))  # inside
    w[::3, 0] = 0.0  # a third on an edge: the hypotenuse, shared with the cell's other face
    w[1::3, 1] = 0.0
    w /= w.sum(1, keepdims=True)
    uv = np.einsum("fk,fkc->fc", w, tc)
    want = np.einsum("fk,fkc->fc", w, colors[faces][:, :, :3].astype(np.float64))
    got = _bilinear(baked.image, uv)
    err = np.abs(got - want)
    assert err.max() <= 1.5, err.max()  # rounding to uint8 only
    assert baked.image.shape[0] == baked.image.shape[1] <= 2048


def test_atlas_cells_neighbour_faces_that_neighbour_on_the_surface():
    mesh = _colourful_sphere(4)
    baked = bake_vertex_colors(mesh.vertices, mesh.faces, mesh.visual.vertex_colors)
    centres_uv = baked.texcoords[baked.face_texcoords].mean(1)  # (F, 2)
    centres_xyz = np.asarray(mesh.vertices)[mesh.faces].mean(1)
    # faces whose atlas positions are within 2 cells of each other lie near on the sphere
    order = np.argsort(centres_uv[:, 0] * 1e6 + centres_uv[:, 1])
    d_uv = np.linalg.norm(np.diff(centres_uv[order], axis=0), axis=1)
    d_xyz = np.linalg.norm(np.diff(centres_xyz[order], axis=0), axis=1)
    close = d_uv < 2 * 8 / baked.image.shape[0]
    rand = np.linalg.norm(centres_xyz - centres_xyz[np.random.default_rng(1).permutation(len(
        centres_xyz))], axis=1)  # fmt: skip
    assert np.median(d_xyz[close]) < 0.25 * np.median(rand)


def test_morton_order_refuses_empty_points():
    with pytest.raises(ValueError, match="points"):
        morton_order(np.zeros((0, 3)))
    assert sorted(morton_order(np.random.default_rng(0).random((50, 3)))) == list(range(50))


def test_bake_refuses_bad_colours():
    mesh = _colourful_sphere(1)
    with pytest.raises(ValueError, match="colors"):
        bake_vertex_colors(mesh.vertices, mesh.faces, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="colors"):
        bake_vertex_colors(mesh.vertices, mesh.faces, np.full((len(mesh.vertices), 3), 2.0))
    with pytest.raises(ValueError, match="faces"):
        bake_vertex_colors(mesh.vertices, mesh.faces + 10_000, mesh.visual.vertex_colors)


def test_rendered_pixels_show_the_vertex_colours():
    """MuJoCo draws the baked texture where the vertices are: the pixel at each visible
    vertex has that vertex's colour (a few /255 of blur), unlike the k-means shades."""
    obj = ObjectModel.from_mesh(_colourful_sphere(4), "sphere")
    textured = vertex_colour_errors(obj, texture=True)
    shades = vertex_colour_errors(obj, texture=False)
    assert len(textured) > 200
    assert np.median(textured) < 4.0, np.median(textured)
    assert np.median(shades) > 3 * np.median(textured), (np.median(shades), np.median(textured))
