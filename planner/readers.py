"""The planner's only contact with the file system: input files turned into arrays.

Every failure becomes an ``InputError`` naming the file and what to do about it.
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np

from planner.errors import InputError
from planner.region import Outline, Region

#: Inputs are refused past these sizes: they cost seconds to read and hold far more than a show.
MAX_PICTURE_PIXELS = 16_000_000
MAX_POINT_ROWS = 200_000
MESH_SUFFIXES = {".obj", ".stl", ".ply", ".glb", ".gltf", ".off"}


def _existing(path: Path, max_bytes: int | None = None, what: str = "") -> Path:
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file; give the path of the file inside it")
    if not path.is_file():
        raise InputError(f"{path}: file not found; check the path")
    if max_bytes is not None and path.stat().st_size > max_bytes:
        raise InputError(
            f"{path}: is larger than the {max_bytes // 2**20} MiB dls reads as {what}; give a smaller file"
        )
    return path


def read_bytes(path: Path, what: str, limit: int = 1024 * 2**20) -> bytes:
    """The whole of an input file, refused with a one-line reason (missing, a folder, unreadable, too big)."""
    path = Path(path)
    _existing(path, limit, what)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or type(exc).__name__}); give {what}") from None


def read_picture(path: Path) -> np.ndarray:
    """RGBA pixels (H, W, 4) uint8 of a PNG/JPEG/… picture."""
    from PIL import Image, UnidentifiedImageError

    _existing(path, 64 * 2**20, "a picture")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(path)  # the header only: the size comes first
        with im:
            w, h = im.size
            if w * h > MAX_PICTURE_PIXELS:
                raise InputError(
                    f"{path}: is {w} x {h} pixels, more than the {MAX_PICTURE_PIXELS // 10**6} megapixels dls reads; "
                    "scale it down"
                )
            return np.asarray(im.convert("RGBA"))
    except InputError:
        raise
    except Image.DecompressionBombError:
        raise InputError(
            f"{path}: has more than {MAX_PICTURE_PIXELS // 10**6} megapixels (more than dls reads); scale it down"
        ) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{path}: not a readable picture ({type(exc).__name__}); give a PNG or JPEG file") from None


def read_mesh(path: Path):
    """A single triangle mesh from OBJ/STL/PLY/GLB (scenes are flattened)."""
    import trimesh

    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(
            f"{path}: unknown 3D model type {path.suffix!r}; use one of {', '.join(sorted(MESH_SUFFIXES))}"
        )
    _existing(path, 100 * 2**20, "a 3D model")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception:  # trimesh raises many types for corrupt files (even ImportError of a text decoder)
        raise InputError(
            f"{path}: cannot be read as a 3D model; check the file is a valid {path.suffix[1:].upper()}"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: the 3D model has no triangles; export it as a triangle mesh")
    return mesh


def read_svg(path: Path, fill: bool) -> Region | Outline:
    """The paths and shapes of an SVG, flattened to polylines in user units with v up."""
    from svgelements import SVG, Shape
    from svgelements import Path as SvgPath

    _existing(path, 16 * 2**20, "an SVG")
    try:
        svg = SVG.parse(str(path))
        shapes = [e for e in svg.elements() if isinstance(e, Shape)]
    except Exception as exc:
        raise InputError(
            f"{path}: cannot be parsed as SVG ({type(exc).__name__}); check the file is valid SVG"
        ) from None
    lines: list[np.ndarray] = []
    for shape in shapes:
        for sub in SvgPath(shape).as_subpaths():
            sub = SvgPath(sub)
            length = sub.length(error=1e-4) if len(sub) else 0.0
            if not length or not math.isfinite(length):
                continue
            pts = np.array(sub.npoint(np.linspace(0.0, 1.0, max(16, min(4000, int(length))))))
            if np.isfinite(pts).all():
                lines.append(pts * [1.0, -1.0])
    if not lines:
        raise InputError(f"{path}: the SVG has no path or shape with length; draw at least one path")
    if fill:
        polys = tuple(ln for ln in lines if len(ln) > 2)
        return Region((polys,))
    return Outline(tuple(lines), (None,) * len(lines))


def read_points(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Rows ``x,y,z[,r,g,b]`` in metres (colours 0-255); one optional header row."""
    _existing(path, 32 * 2**20, "a point file")
    try:
        with open(path, newline="") as fh:
            rows = [(n, r) for n, r in enumerate(csv.reader(fh), start=1) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(
            f"{path}: cannot be read as CSV ({type(exc).__name__}); give a text file of x,y,z[,r,g,b] rows"
        ) from None
    if rows and not _is_number(rows[0][1][0]):
        rows = rows[1:]
    if not rows:
        raise InputError(f"{path}: no point rows; give rows of x,y,z[,r,g,b]")
    if len(rows) > MAX_POINT_ROWS:
        raise InputError(f"{path}: has {len(rows)} points, more than the {MAX_POINT_ROWS} dls reads; thin them out")
    width = len(rows[0][1])
    if width not in (3, 6):
        raise InputError(f"{path}: line {rows[0][0]} has {width} columns; give x,y,z or x,y,z,r,g,b")
    values = np.empty((len(rows), width))
    for k, (line, row) in enumerate(rows):
        if len(row) != width:
            raise InputError(
                f"{path}: line {line} has {len(row)} columns, expected {width}; make every row the same shape"
            )
        try:
            values[k] = [float(c) for c in row]
        except ValueError:
            raise InputError(f"{path}: line {line} has a value that is not a number; fix {','.join(row)!r}") from None
        if not np.isfinite(values[k]).all():
            raise InputError(f"{path}: line {line} has NaN or infinite values; give finite coordinates")
    colors = None
    if width == 6:
        rgb = values[:, 3:]
        bad = np.flatnonzero(((rgb < 0) | (rgb > 255)).any(axis=1))
        if len(bad):
            raise InputError(f"{path}: line {rows[bad[0]][0]} has a colour outside 0-255; give r,g,b as 0-255")
        colors = np.rint(rgb).astype(np.uint8)
    return values[:, :3], colors


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
