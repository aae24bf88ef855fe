"""Every formation source: exact count, guaranteed spacing, points on the shape, determinism."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from planner.formation import FormationSpec, build_domain, make_formation
from planner.placement import Placement
from planner.raster import Raster
from planner.region import Outline, Region
from planner.shapes import SHAPES


def closest_pair(points: np.ndarray) -> float:
    """Independent check of spacing: the closest pair through a KD-tree."""
    d, _ = cKDTree(points).query(points, k=2)
    return float(d[:, 1].min())


def local_points(spec: FormationSpec, formation):
    domain = build_domain(spec)
    transform = formation.placement.fit(*domain.bounds())
    return domain, transform, transform.inverse(formation.points_m)


def distance_to_polylines(pts: np.ndarray, lines) -> np.ndarray:
    a = np.concatenate([ln[:-1] for ln in lines])
    b = np.concatenate([ln[1:] for ln in lines])
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", pts[:, None, :] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-300), 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(pts[:, None, :] - nearest, axis=2).min(axis=1)


def check_common(spec: FormationSpec, formation) -> None:
    assert len(formation) == spec.count
    assert formation.points_m.shape == (spec.count, 3)
    assert formation.colors_rgb.shape == (spec.count, 3) and formation.colors_rgb.dtype == np.uint8
    assert closest_pair(formation.points_m) >= spec.min_spacing_m
    assert np.isclose(closest_pair(formation.points_m), formation.min_spacing_m)


@pytest.mark.parametrize("text", ["HELLO", "1", "TSAG", "A&B?", "0-9!"])
def test_filled_text_points_lie_inside_the_glyphs(text):
    spec = FormationSpec("text", text, count=24, placement=Placement(size_m=40.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain, transform, uv = local_points(spec, f)
    assert isinstance(domain, Region)
    assert domain.contains(uv).all()
    # Vertical plane facing the audience by default: every point at the same depth.
    assert np.ptp(f.points_m[:, 1]) < 1e-9


def test_text_outline_points_lie_on_the_glyph_edges():
    spec = FormationSpec("text", "OK", count=40, fill="outline", placement=Placement(size_m=40.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain, transform, uv = local_points(spec, f)
    assert isinstance(domain, Outline)
    assert distance_to_polylines(uv, domain.lines).max() < 1e-6 * transform.scale + 1e-6


@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("fill", ["fill", "outline"])
def test_every_builtin_shape_fills_and_outlines(shape, fill):
    spec = FormationSpec("shape", shape, count=30, fill=fill, placement=Placement(size_m=30.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain, transform, uv = local_points(spec, f)
    if fill == "fill":
        assert domain.contains(uv).all()
    else:
        assert distance_to_polylines(uv, domain.lines).max() < 1e-6


def test_picture_drones_take_the_colour_of_their_pixel(tmp_path):
    from PIL import Image

    rgb = np.zeros((60, 90, 3), dtype=np.uint8)
    rgb[10:50, 5:40] = (255, 0, 0)
    rgb[10:50, 50:85] = (0, 80, 255)
    Image.fromarray(rgb).save(tmp_path / "flag.png")
    spec = FormationSpec("picture", str(tmp_path / "flag.png"), count=50, placement=Placement(size_m=30.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain, transform, uv = local_points(spec, f)
    assert isinstance(domain, Raster)
    assert (domain.color_at(uv) == f.colors_rgb).all()
    assert {tuple(c) for c in f.colors_rgb} == {(255, 0, 0), (0, 80, 255)}
    # Both blocks are lit, in proportion to their area (equal here).
    red = (f.colors_rgb[:, 0] == 255).sum()
    assert 20 <= red <= 30


def test_bright_pixel_selection_ignores_dark_pixels(tmp_path):
    from PIL import Image

    rgb = np.full((40, 40, 3), 30, dtype=np.uint8)
    rgb[5:35, 5:20] = 250
    Image.fromarray(rgb).save(tmp_path / "bright.jpg", quality=95)
    spec = FormationSpec(
        "picture", str(tmp_path / "bright.jpg"), count=12, pixels="bright", placement=Placement(size_m=40.0)
    )
    f = make_formation(spec)
    check_common(spec, f)
    assert (f.colors_rgb.astype(int).mean(axis=1) > 128).all()


def test_bright_pixels_include_saturated_colours(tmp_path):
    from PIL import Image

    rgb = np.zeros((40, 40, 3), dtype=np.uint8)
    rgb[5:35, 4:18] = (255, 0, 0)
    rgb[5:35, 22:36] = (0, 0, 255)
    Image.fromarray(rgb).save(tmp_path / "flags.png")
    spec = FormationSpec(
        "picture", str(tmp_path / "flags.png"), count=16, pixels="bright", placement=Placement(size_m=40.0)
    )
    f = make_formation(spec)
    check_common(spec, f)
    colours = {tuple(c) for c in f.colors_rgb.tolist()}
    assert colours == {(255, 0, 0), (0, 0, 255)}


def test_svg_outline_points_lie_on_the_paths(tmp_path):
    (tmp_path / "logo.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="200" height="100">'
        '<circle cx="50" cy="50" r="40"/><path d="M 110 10 L 190 10 L 190 90 Z"/></svg>'
    )
    spec = FormationSpec("svg", str(tmp_path / "logo.svg"), count=30, placement=Placement(size_m=60.0))
    f = make_formation(spec)
    check_common(spec, f)
    _, transform, uv = local_points(spec, f)
    svg_xy = uv * [1, -1]  # back to SVG's y-down user units
    on_circle = np.abs(np.linalg.norm(svg_xy - [50, 50], axis=1) - 40) < 0.05
    triangle = [np.array([[110, 10], [190, 10], [190, 90], [110, 10]], float)]
    on_triangle = distance_to_polylines(svg_xy, triangle) < 0.05
    assert (on_circle | on_triangle).all()
    assert on_circle.sum() > 5 and on_triangle.sum() > 5


@pytest.mark.parametrize("model", ["sphere", "torus", "cup", "car"])
def test_builtin_models_surface_points_lie_on_the_surface(model):
    spec = FormationSpec("mesh", model, count=150, placement=Placement(size_m=50.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain, transform, local = local_points(spec, f)
    _, distance, _ = trimesh.proximity.closest_point(domain.mesh, local)
    assert distance.max() * transform.scale < 1e-3


def test_volume_sampling_fills_the_inside():
    spec = FormationSpec(
        "mesh", "sphere", count=80, fill="volume", placement=Placement(size_m=20.0, center_m=(0, 0, 30))
    )
    f = make_formation(spec)
    check_common(spec, f)
    r = np.linalg.norm(f.points_m - [0, 0, 30], axis=1)
    assert r.max() <= f.placement.size_m / 2 + 1e-9  # inside the sphere they were sampled in
    assert np.ptp(f.points_m, axis=0).max() == pytest.approx(20.0, rel=0.01)  # which the drones span
    assert r.min() < 5.0  # some drones deep inside, not only on the skin


@pytest.mark.parametrize(
    "kind,source,fill",
    [("shape", s, fill) for s in sorted(SHAPES) for fill in ("fill", "outline")]
    + [("text", "HELLO", "fill"), ("text", "8", "outline"), ("mesh", "torus", "surface"), ("mesh", "cup", "volume")],
)
def test_the_drones_span_the_size_asked(kind, source, fill):
    """--size is the drones' own largest extent (sampled drones stop short of a shape's edge)."""
    spec = FormationSpec(kind, source, count=40, fill=fill, placement=Placement(size_m=30.0))
    f = make_formation(spec)
    check_common(spec, f)
    domain = build_domain(spec)
    span = (
        np.ptp(f.placement.fit(*domain.bounds()).inverse(f.points_m), axis=0).max()
        * f.placement.fit(*domain.bounds()).scale
    )
    assert span == pytest.approx(30.0, rel=0.01)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_mesh_files_of_every_format(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(4.0, 2.0, 1.0))
    path = tmp_path / f"box{suffix}"
    mesh.export(path)
    spec = FormationSpec("mesh", str(path), count=60, placement=Placement(size_m=30.0))
    f = make_formation(spec)
    check_common(spec, f)
    _, transform, local = local_points(spec, f)
    _, distance, _ = trimesh.proximity.closest_point(mesh, local)
    assert distance.max() * transform.scale < 1e-3


def test_point_file_kept_whole_or_thinned(tmp_path):
    grid = np.stack(np.meshgrid(np.arange(10) * 2.0, [0.0], np.arange(6) * 2.0 + 20), -1).reshape(-1, 3)
    rows = "\n".join(f"{x},{y},{z},{i % 256},10,20" for i, (x, y, z) in enumerate(grid))
    (tmp_path / "pts.csv").write_text("x,y,z,r,g,b\n" + rows + "\n")
    whole = make_formation(FormationSpec("points", str(tmp_path / "pts.csv"), placement=Placement(size_m=None)))
    assert np.array_equal(whole.points_m, grid)
    assert (whole.colors_rgb[:, 0] == np.arange(60) % 256).all()
    spec = FormationSpec(
        "points", str(tmp_path / "pts.csv"), count=20, min_spacing_m=2.0, placement=Placement(size_m=None)
    )
    thin = make_formation(spec)
    check_common(spec, thin)
    # Each chosen point is one of the file's points, with its colour.
    idx = cKDTree(grid).query(thin.points_m)[1]
    assert np.allclose(grid[idx], thin.points_m)
    assert (whole.colors_rgb[idx] == thin.colors_rgb).all()


def test_same_seed_same_points_other_seed_other_points():
    a = make_formation(FormationSpec("text", "HI", count=30, seed=3, placement=Placement(size_m=30.0)))
    b = make_formation(FormationSpec("text", "HI", count=30, seed=3, placement=Placement(size_m=30.0)))
    c = make_formation(FormationSpec("text", "HI", count=30, seed=4, placement=Placement(size_m=30.0)))
    assert np.array_equal(a.points_m, b.points_m)
    assert not np.array_equal(a.points_m, c.points_m)


def test_requested_spacing_gives_as_many_drones_as_fit():
    spec = FormationSpec("shape", "circle", spacing_m=2.0, placement=Placement(size_m=20.0))
    f = make_formation(spec)
    assert closest_pair(f.points_m) >= 2.0
    # A disc of radius 10 m holds about 90 drones in a 2 m hex lattice; blue noise gets most of them.
    assert 50 <= len(f) <= 95


def test_placement_size_centre_and_orientation():
    spec = FormationSpec("shape", "star", count=20, placement=Placement(size_m=25.0, center_m=(5.0, 8.0, 40.0)))
    f = make_formation(spec)
    extent = np.ptp(f.points_m, axis=0)
    assert extent[0] <= 25.0 + 1e-9 and extent[2] <= 25.0 + 1e-9 and extent[1] < 1e-9
    assert np.allclose(f.points_m[:, 1], 8.0)
    flat = make_formation(
        FormationSpec(
            "shape", "star", count=20, placement=Placement(size_m=25.0, plane="horizontal", center_m=(0, 0, 30))
        )
    )
    assert np.allclose(flat.points_m[:, 2], 30.0)
    turned = make_formation(
        FormationSpec("shape", "star", count=20, placement=Placement(size_m=25.0, yaw_deg=90.0, center_m=(0, 0, 30)))
    )
    assert np.ptp(turned.points_m[:, 0]) < 1e-6 and np.ptp(turned.points_m[:, 1]) > 10


def test_small_svg_shapes_get_drones_or_are_named(run_cli, tmp_path):
    """A small square and a small triangle beside a large rectangle get drones (candidates were
    taken along the first 85 % of the outline only, so the last shapes of an SVG got none); a speck
    too small to hold any is named, with where it is, instead of being found dark in the sky."""
    (tmp_path / "logo.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="200" height="100">'
        '<rect x="10" y="10" width="120" height="80"/><path d="M 160 40 L 166 40 L 166 46 L 160 46 Z"/>'
        '<path d="M 150 80 L 156 80 L 153 85 Z"/><path d="M 180 80 L 180.01 80 L 180.01 80.01 L 180 80.01 Z"/></svg>'
    )
    spec = FormationSpec("svg", str(tmp_path / "logo.svg"), count=30, fill="outline", placement=Placement(size_m=40.0))
    f = make_formation(spec)
    assert len(f.notes) == 1 and "shape 4 (" in f.notes[0] and "got no drone" in f.notes[0]
    local = f.placement.fit(*build_domain(spec).bounds()).inverse(f.points_m)
    assert ((local[:, 0] > 159) & (local[:, 0] < 167)).sum() >= 1  # the square
    assert ((local[:, 0] > 149) & (local[:, 0] < 157)).sum() >= 1  # the triangle
    code, out, _ = run_cli(
        "formation",
        "svg",
        tmp_path / "logo.svg",
        "-n",
        "30",
        "--fill",
        "outline",
        "--size",
        "40",
        "-o",
        tmp_path / "p.csv",
    )
    assert code == 0 and "warning: svg" in out and "shape 4" in out


def test_stored_builtin_meshes_are_what_their_code_makes():
    """The built-ins ship as arrays (no trimesh for their surfaces); after changing a built-in,
    ``python -m planner.meshes`` writes them again, and this test says when that was forgotten."""
    from planner import meshes

    for name in ("car", "sphere", "torus", "cup"):
        stored = meshes.builtin_model(name, "surface")
        made = meshes.build_builtin(name)
        assert stored.faces.shape == made.faces.shape, name
        assert np.allclose(stored.vertices, made.vertices, atol=1e-9), name
        assert stored.area == pytest.approx(made.area, rel=1e-9)
