"""Formations: content (text, shapes, pictures, SVG, 3D models, point files) to goal points.

``make_formation`` turns a ``FormationSpec`` into exactly the requested number of evenly spread
points in the show frame, every pair at least ``min_spacing_m`` apart, or refuses with the size
or count that would fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from planner import budget, meshes, neighbours, readers, sampling
from planner.choices import DEFAULT_FILL, KINDS, PLANAR_FILLS
from planner.domain import Domain, PointSet
from planner.errors import InputError
from planner.picture import picture_domain
from planner.placement import Placement, Transform
from planner.raster import Raster, rasterize
from planner.region import Outline, Region
from planner.shapes import shape_region

WHITE = (255, 255, 255)
#: Area per point of a hexagonal lattice at unit spacing.
HEX_AREA_PER_POINT = np.sqrt(3.0) / 2


@dataclass(frozen=True)
class FormationSpec:
    """What a formation is made of and where it goes. ``source`` is text, a shape or model name, or a file."""

    kind: str
    source: str
    name: str = ""
    count: int | None = None
    spacing_m: float | None = None
    placement: Placement = field(default_factory=Placement)
    fill: str | None = None
    font: str | None = None
    pixels: str = "foreground"
    threshold: float | None = None
    color_rgb: tuple[int, int, int] = WHITE
    min_spacing_m: float = 1.5
    seed: int = 0

    @property
    def label(self) -> str:
        return self.name or f"{self.kind} {self.source!r}"


@dataclass(frozen=True)
class Formation:
    name: str
    points_m: np.ndarray  # (M, 3) show frame
    colors_rgb: np.ndarray  # (M, 3) uint8
    min_spacing_m: float  # achieved
    placement: Placement | None = None  # where the source was put to give these drones
    notes: tuple[str, ...] = ()  # what the operator should know (a shape of an SVG left empty)

    def __len__(self) -> int:
        return len(self.points_m)


def build_domain(spec: FormationSpec, base_dir: Path | None = None) -> Domain:
    """The sampleable geometry of a spec, in the source's own local coordinates."""
    fill = spec.fill or DEFAULT_FILL.get(spec.kind, "fill")
    path = Path(spec.source) if base_dir is None else base_dir / spec.source
    if spec.kind in ("text", "shape", "svg") and fill not in PLANAR_FILLS:
        raise InputError(
            f"{spec.label}: fill = {fill!r} is not known for {spec.kind}; use one of {', '.join(PLANAR_FILLS)}"
        )
    if spec.kind == "text":
        from planner.text import text_region  # matplotlib's font machinery: text only

        region = text_region(spec.source, spec.font)
        return region if fill == "fill" else region.outline()
    if spec.kind == "shape":
        region = shape_region(spec.source)
        return region if fill == "fill" else region.outline()
    if spec.kind == "svg":
        return readers.read_svg(path, fill == "fill")
    if spec.kind == "picture":
        return picture_domain(readers.read_picture(path), spec.pixels, spec.threshold, name=str(path))
    if spec.kind == "mesh":
        if spec.source in meshes.BUILTIN_MODELS and not path.is_file():
            return meshes.builtin_model(spec.source, fill)
        if not path.suffix and not path.exists():
            raise InputError(
                f"model {spec.source!r}: no such built-in model or file; use one of "
                f"{', '.join(sorted(meshes.BUILTIN_MODELS))} or a 3D model file"
            )
        return meshes.model_from_mesh(readers.read_mesh(path), fill, str(path))
    if spec.kind == "points":
        pts, colors = readers.read_points(path)
        return PointSet(pts, colors, dim=2)
    raise InputError(f"unknown formation kind {spec.kind!r}; use one of {', '.join(KINDS)}")


#: A formation whose drones span more than this fraction off its size is placed again, scaled.
SIZE_TOLERANCE = 0.01


def make_formation(spec: FormationSpec, base_dir: Path | None = None) -> Formation:
    """The formation's drones, spanning ``size_m`` themselves: drones sampled inside an outline stop
    short of its edge (40 on a 20 m circle spanned 17.6 m), so the source is placed once more,
    larger by what the first placement fell short."""
    if spec.count is not None and spec.count < 1:
        raise InputError(f"{spec.label}: count = {spec.count}; give at least 1 drone")
    if spec.count is not None:
        budget.check_drones(spec.count, spec.label, f"use count = {budget.MAX_DRONES} or fewer")
    domain = build_domain(spec, base_dir)
    size = spec.placement.size_m
    first = spec
    if size is not None and isinstance(domain, Raster) and spec.count:
        # A picture's drones stop about two spacings short of its extent: place it that much larger
        # at once (a second placement costs half a second on 1,588 drones).
        lo, hi = domain.bounds()
        scale = size / float(np.max(hi - lo))
        spacing = scale * _hex_spacing(domain.area(), spec.count)
        if 2 * spacing < 0.2 * size:
            first = replace(spec, placement=replace(spec.placement, size_m=size * size / (size - 2 * spacing)))
    try:
        formation = _make(first, domain)
    except InputError:
        if first is spec:
            raise
        formation = _make(spec, domain)  # refused (or not) in the size the operator gave
    if size is None or len(formation) < 2 or spec.kind == "points":
        return formation
    span = _span(formation, domain)
    if span <= 0 or abs(span / size - 1) <= SIZE_TOLERANCE:
        return formation
    placed = formation.placement.size_m
    grown = replace(spec, placement=replace(spec.placement, size_m=placed * size / span))
    try:
        return _make(grown, domain)
    except InputError:
        return formation  # the larger placement does not fit: keep the first


def _span(formation: Formation, domain: Domain) -> float:
    """The drones' largest extent along the source's own axes, in metres."""
    transform = formation.placement.fit(*domain.bounds())
    return float(np.ptp(transform.inverse(formation.points_m), axis=0).max()) * transform.scale


def _make(spec: FormationSpec, domain: Domain) -> Formation:
    transform = spec.placement.fit(*domain.bounds())
    rng = np.random.default_rng(spec.seed)
    if spec.count is None and spec.spacing_m is None and not isinstance(domain, PointSet):
        raise InputError(f"{spec.label}: give a drone count or a spacing in metres")
    if spec.spacing_m is not None and not isinstance(domain, PointSet):
        _check_spacing_cost(spec, domain, transform, np.random.default_rng(spec.seed))
    source = domain
    if isinstance(domain, (Region, Raster)):
        domain = _banded(domain, spec, transform)

    if spec.count is not None:
        cand_local, cand_rgb = _candidates(domain, spec.count * sampling.CANDIDATES_PER_POINT, rng)
        cand = transform.apply(cand_local)
        if spec.count > len(cand):
            raise InputError(
                f"{spec.label}: {spec.count} drones asked for but the source has only {len(cand)} points; ask for at most {len(cand)}"
            )
        if spec.count > sampling.capacity_bound(cand, spec.min_spacing_m):
            # Cannot fit: skip the spreading, the farthest-first order alone gives the advice.
            order, gaps = sampling.farthest_point_order(cand, spec.count, int(rng.integers(len(cand))))
            raise InputError(_does_not_fit(spec, domain, cand, cand[order], float(gaps[-1])))
        if spec.count == len(cand) and isinstance(domain, PointSet):
            chosen = np.arange(len(cand))
        else:
            chosen = sampling.select_blue_noise(cand, spec.count, rng)
    elif spec.spacing_m is not None:
        chosen, cand, cand_rgb = _at_spacing(domain, transform, max(spec.spacing_m, spec.min_spacing_m), rng)
    else:  # a point file taken whole
        cand_local, cand_rgb = domain.sample(0, rng)
        cand, chosen = transform.apply(cand_local), np.arange(len(cand_local))

    points = cand[chosen]
    budget.check_drones(len(points), spec.label, "give a count or a larger spacing")
    achieved = sampling.min_spacing(points)
    if achieved < spec.min_spacing_m - 1e-9:
        raise InputError(_does_not_fit(spec, domain, cand, points, achieved))
    colors = (
        np.tile(np.array(spec.color_rgb, dtype=np.uint8), (len(points), 1)) if cand_rgb is None else cand_rgb[chosen]
    )
    notes = _empty_shapes(spec, source, transform, points) if spec.kind == "svg" else ()
    return Formation(spec.label, points, np.ascontiguousarray(colors, dtype=np.uint8), achieved, spec.placement, notes)


def _empty_shapes(spec: FormationSpec, domain: Domain, transform: Transform, points: np.ndarray) -> tuple[str, ...]:
    """A sentence for each closed shape of an SVG that got no drone (smaller than the spacing)."""
    local = transform.inverse(points)
    if isinstance(domain, Outline):
        shapes, holes = domain.lines, [False] * len(domain.lines)
        reach = max(spec.min_spacing_m, spec.spacing_m or 0.0) / transform.scale
        near = [bool((np.linalg.norm(local[:, None] - line[None], axis=2) < reach).any()) for line in shapes]
    else:
        shapes = domain.parts[0] if isinstance(domain, Region) else ()
        holes = [_inside_others(k, shapes) for k in range(len(shapes))]
        near = [bool(Region(((poly,),)).contains(local).any()) for poly in shapes]
    out = []
    for k, (poly, hole, lit) in enumerate(zip(shapes, holes, near)):
        if lit or hole:
            continue
        centre = transform.apply((poly.min(axis=0) + poly.max(axis=0)) / 2)
        across = float(np.ptp(poly, axis=0).max()) * transform.scale
        out.append(
            f"{spec.label}: shape {k + 1} ({across:.1f} m across, at x = {centre[0]:.1f}, z = {centre[2]:.1f} m) got "
            "no drone: it is small for the spacing; give more drones, a larger size, or leave it out of the SVG"
        )
    return tuple(out)


def _inside_others(k: int, polygons) -> bool:
    """Whether polygon k lies inside another one (a counter, like the hole of an O)."""
    first = polygons[k][:1]
    return any(Region(((p,),)).contains(first)[0] for j, p in enumerate(polygons) if j != k)


def _check_spacing_cost(spec: FormationSpec, domain: Domain, transform: Transform, rng: np.random.Generator) -> None:
    """Refuse a spacing that would fill the formation with more drones than dls plans, before
    selecting them: the count is estimated from the domain's length, area or volume."""
    scale, spacing = transform.scale, max(spec.spacing_m, spec.min_spacing_m)
    if isinstance(domain, Outline):
        length = sum(float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) for line in domain.lines)
        estimate, dims = length * scale / spacing, 1
    elif isinstance(domain, meshes.Model) and domain.fill == "volume":
        estimate, dims = abs(domain.mesh.volume) * scale**3 / (spacing**3 / np.sqrt(2)), 3  # close packing
    elif isinstance(domain, meshes.Model):
        estimate, dims = domain.area * scale**2 / (HEX_AREA_PER_POINT * spacing**2), 2
    elif isinstance(domain, Raster):
        estimate, dims = domain.area() * scale**2 / (HEX_AREA_PER_POINT * spacing**2), 2
    else:  # a region: its area by Monte Carlo over the bounding box
        lo, hi = domain.bounds()
        covered = float(np.mean(domain.contains(lo + rng.random((20000, 2)) * (hi - lo))))
        estimate, dims = covered * float(np.prod(hi - lo)) * scale**2 / (HEX_AREA_PER_POINT * spacing**2), 2
    if estimate > budget.MAX_DRONES:
        fits = spacing * (estimate / budget.MAX_DRONES) ** (1 / dims)
        raise InputError(
            f"{spec.label}: at spacing_m = {spacing:g} it holds about {estimate:.0f} drones, more than dls plans "
            f"({budget.MAX_DRONES}); use spacing_m = {math.ceil(fits * 10) / 10:g} or more, or a count"
        )


def _hex_spacing(area: float, count: int) -> float:
    """The spacing ``count`` points have when they fill ``area`` in a hexagonal packing."""
    return float(np.sqrt(area / (HEX_AREA_PER_POINT * count)))


def _banded(domain: Region | Raster, spec: FormationSpec, transform: Transform) -> Raster:
    """A filled planar domain as a raster restricted to its medial band at the expected spacing."""
    raster = domain if isinstance(domain, Raster) else rasterize(domain)
    if spec.spacing_m is not None:
        spacing = max(spec.spacing_m, spec.min_spacing_m) / transform.scale
    else:
        spacing = _hex_spacing(raster.area(), spec.count)
    if isinstance(domain, Region):
        raster = rasterize(domain, spacing)
    return raster.medial_band(spacing)


def _candidates(domain: Domain, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
    return domain.sample(max(n, 4000), rng)


def _at_spacing(domain: Domain, transform: Transform, spacing: float, rng: np.random.Generator):
    """As many points as fit at ``spacing``: grow the candidate set until it is dense enough."""
    n = 20000
    while True:
        cand_local, cand_rgb = domain.sample(n, rng)
        cand = transform.apply(cand_local)
        chosen = sampling.select_at_spacing(cand, spacing, len(cand), rng)
        if len(chosen) * sampling.CANDIDATES_PER_POINT <= len(cand) or isinstance(domain, PointSet) or n >= 2_000_000:
            return chosen, cand, cand_rgb
        n = len(chosen) * sampling.CANDIDATES_PER_POINT * 2


def _does_not_fit(spec: FormationSpec, domain: Domain, cand: np.ndarray, points: np.ndarray, achieved: float) -> str:
    need = spec.min_spacing_m
    if isinstance(domain, PointSet) and spec.placement.size_m is None:
        a, b = neighbours.tree(points).query_pairs(achieved + 1e-9, output_type="ndarray")[0]
        return (
            f"{spec.label}: two points (rows {a + 1} and {b + 1} of the data) are {achieved:.2f} m apart, "
            f"below the minimum spacing of {need:g} m; spread the points or set a size to scale them"
        )
    fits = len(sampling.select_at_spacing(cand, need, len(points), np.random.default_rng(spec.seed)))
    size = spec.placement.size_m
    # Scaling the same selection by need / achieved spaces it exactly: the advice is sure to work.
    grow = math.ceil(size * need / achieved * 10) / 10 if size and achieved > 0 else None
    where = f"size {size:g} m" if size else "its own size"
    most = f"at most {fits} drone{'s' * (fits != 1)}"
    fix = f"use size_m = {grow:g} or more, or {most}" if grow else f"use {most}"
    return f"{spec.label}: {len(points)} drones do not fit in {where} at {need:g} m spacing (closest pair {achieved:.2f} m); {fix}"
