"""3D models as domains: surfaces or volumes of triangle meshes, and procedural built-ins.

Built-ins made of several parts (a car body, its cabin, four wheels) are joined by a boolean
union first, so the drones show only the outer skin.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner.errors import InputError

if TYPE_CHECKING:
    import trimesh

MESH_FILLS = ("surface", "volume")
#: Voxels along a model's largest extent when sampling its volume.
VOLUME_VOXELS = 80


@dataclass(frozen=True)
class Model:
    """A triangle mesh as arrays (``vertices`` (V, 3), ``faces`` (F, 3)); trimesh is loaded only
    for what needs it (volumes, files), not for sampling a surface."""

    vertices: np.ndarray
    faces: np.ndarray
    fill: str = "surface"
    loaded: trimesh.Trimesh | None = None  # the mesh as read from a file, if it was

    @property
    def dim(self) -> int:
        return 3 if self.fill == "volume" else 2

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # lazily: 0.5 s of imports

        return self.loaded if self.loaded is not None else trimesh.Trimesh(self.vertices, self.faces, process=False)

    @cached_property
    def _triangle_areas(self) -> np.ndarray:
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    @property
    def area(self) -> float:
        return float(self._triangle_areas.sum())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, None]:
        if self.fill == "surface":
            return self._sample_surface(n, rng), None
        return self._sample_volume(n, rng), None

    def _sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform points on the surface: a triangle in proportion to its area, then a uniform
        point in it (the square root keeps barycentric samples uniform)."""
        cum = np.cumsum(self._triangle_areas)
        face = np.minimum(np.searchsorted(cum, rng.random(n) * cum[-1]), len(cum) - 1)
        a, b, c = (self.vertices[self.faces[face, k]] for k in range(3))
        r1, r2 = np.sqrt(rng.random((n, 1))), rng.random((n, 1))
        return (1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c

    def _sample_volume(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Jittered points in voxels strictly inside the mesh (the voxel shell touching the surface,
        grown by one, is left out), so every candidate is inside without per-point ray tests."""
        import trimesh
        from scipy import ndimage

        pitch = float(self.mesh.extents.max()) / VOLUME_VOXELS
        grid = self.mesh.voxelized(pitch)
        shell = grid.matrix
        interior = ndimage.binary_fill_holes(shell) & ~ndimage.binary_dilation(shell)
        cells = np.argwhere(interior)
        if len(cells) == 0:
            raise InputError('the model is too thin to hold drones inside; use fill = "surface"')
        pick = cells[rng.integers(len(cells), size=n)] + rng.uniform(-0.5, 0.5, size=(n, 3))
        return trimesh.transform_points(pick, grid.transform)


def model_from_mesh(mesh: trimesh.Trimesh, fill: str, name: str) -> Model:
    if fill not in MESH_FILLS:
        raise InputError(f"{name}: fill = {fill!r} is not known for a 3D model; use one of {', '.join(MESH_FILLS)}")
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise InputError(f"{name}: the mesh has no faces with area; give a model with triangles")
    if fill == "volume" and not mesh.is_watertight:
        raise InputError(
            f'{name}: the mesh is not watertight, so it has no inside; use fill = "surface" or repair the mesh'
        )
    return Model(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces), fill, mesh)


# --- procedural built-ins -------------------------------------------------------------------


def _loft(
    xs: np.ndarray, zc: np.ndarray, half_w: np.ndarray, half_h: np.ndarray, power: float = 4.0, k: int = 48
) -> trimesh.Trimesh:
    """A closed tube along x with super-elliptic cross-sections (rounded rectangles)."""
    import trimesh

    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    cy = np.sign(np.cos(t)) * np.abs(np.cos(t)) ** (2 / power)
    cz = np.sign(np.sin(t)) * np.abs(np.sin(t)) ** (2 / power)
    n = len(xs)
    ring = np.stack([np.repeat(xs[:, None], k, 1), half_w[:, None] * cy, zc[:, None] + half_h[:, None] * cz], axis=2)
    verts = np.vstack([ring.reshape(-1, 3), [[xs[0], 0.0, zc[0]], [xs[-1], 0.0, zc[-1]]]])
    idx = np.arange(n * k).reshape(n, k)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = idx[1:], np.roll(idx[1:], -1, axis=1)
    side = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    first, last = n * k, n * k + 1
    cap0 = np.column_stack([np.full(k, first), idx[0], np.roll(idx[0], -1)])
    cap1 = np.column_stack([np.full(k, last), np.roll(idx[-1], -1), idx[-1]])
    mesh = trimesh.Trimesh(verts, np.vstack([side, cap0, cap1]), process=True)
    mesh.fix_normals()
    return mesh


def sphere() -> tuple[trimesh.Trimesh, ...]:
    import trimesh

    return (trimesh.creation.icosphere(subdivisions=4, radius=1.0),)


def torus() -> tuple[trimesh.Trimesh, ...]:
    import trimesh

    return (trimesh.creation.torus(major_radius=1.0, minor_radius=0.38, major_sections=96, minor_sections=32),)


def cup() -> tuple[trimesh.Trimesh, ...]:
    """A trophy: a plinth, a slender stem flaring into a body, and a globe on top (revolved profile)."""
    import trimesh

    t = np.linspace(-np.pi / 2, np.pi / 2, 24)
    globe = np.column_stack([0.24 * np.abs(np.cos(t)), 1.02 + 0.24 * np.sin(t)])
    globe[-1, 0] = 0.0
    profile = np.vstack(
        [
            [[0.0, 0.0], [0.34, 0.0], [0.34, 0.07], [0.30, 0.09], [0.30, 0.16], [0.26, 0.18]],
            [[0.17, 0.24], [0.14, 0.32], [0.15, 0.42], [0.20, 0.55], [0.26, 0.66], [0.28, 0.74], [0.22, 0.80]],
            globe[globe[:, 1] > 0.80],
        ]
    )
    mesh = trimesh.creation.revolve(profile, sections=64)
    mesh.fix_normals()
    return (mesh,)


def car() -> tuple[trimesh.Trimesh, ...]:
    """A saloon-like car seen from the side: lower body, cabin and four wheels, x forward."""
    import trimesh

    xs = np.linspace(-2.25, 2.25, 40)
    top = np.interp(xs, [-2.25, -2.1, -1.6, 1.3, 2.1, 2.25], [0.70, 0.92, 0.98, 0.95, 0.80, 0.62])
    bottom = np.interp(xs, [-2.25, -2.1, 2.1, 2.25], [0.42, 0.32, 0.32, 0.40])
    body = _loft(xs, (top + bottom) / 2, np.full_like(xs, 0.9), (top - bottom) / 2)
    cx = np.linspace(-1.45, 1.05, 24)
    roof = np.interp(cx, [-1.45, -0.9, 0.35, 1.05], [0.92, 1.42, 1.45, 0.92])
    cabin = _loft(
        cx, (roof + 0.9) / 2, np.interp(cx, [-1.45, 0.0, 1.05], [0.78, 0.74, 0.80]), (roof - 0.9) / 2, power=3.0
    )
    wheels = []
    for x in (-1.4, 1.4):
        for y in (-0.8, 0.8):
            w = trimesh.creation.cylinder(radius=0.34, height=0.26, sections=48)
            w.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
            w.apply_translation([x, y, 0.34])
            wheels.append(w)
    return (body, cabin, *wheels)


BUILTIN_MODELS = {"sphere": sphere, "torus": torus, "cup": cup, "trophy": cup, "car": car}


#: The built-ins' joined meshes as arrays, so that a built-in's surface needs no trimesh (its import
#: and the boolean union took a second for the car); ``python -m planner.meshes`` writes them again.
BUILTIN_ARRAYS = Path(__file__).resolve().parent / "models"


def build_builtin(name: str) -> trimesh.Trimesh:
    """A built-in model made from its parts with trimesh (and joined by a boolean union)."""
    import trimesh

    parts = BUILTIN_MODELS[name]()
    return parts[0] if len(parts) == 1 else trimesh.boolean.union(list(parts), engine="manifold")


def builtin_model(name: str, fill: str) -> Model:
    if name not in BUILTIN_MODELS:
        raise InputError(
            f"unknown built-in model {name!r}; use one of {', '.join(sorted(BUILTIN_MODELS))} or a mesh file"
        )
    if fill not in MESH_FILLS:
        raise InputError(
            f"model {name}: fill = {fill!r} is not known for a 3D model; use one of {', '.join(MESH_FILLS)}"
        )
    stored = BUILTIN_ARRAYS / f"{BUILTIN_MODELS[name].__name__}.npz"
    if stored.is_file():
        with np.load(stored) as arrays:
            return Model(arrays["vertices"], arrays["faces"], fill)
    mesh = build_builtin(name)
    return Model(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces), fill, mesh)


def write_builtins() -> list[Path]:
    """Make every built-in with trimesh and store its arrays (run after changing a built-in)."""
    BUILTIN_ARRAYS.mkdir(exist_ok=True)
    out = []
    for name, make in BUILTIN_MODELS.items():
        path = BUILTIN_ARRAYS / f"{make.__name__}.npz"
        if path not in out:  # "trophy" is the cup
            mesh = build_builtin(name)
            np.savez_compressed(path, vertices=np.asarray(mesh.vertices, dtype=float), faces=np.asarray(mesh.faces))
            out.append(path)
    return out


if __name__ == "__main__":
    for path in write_builtins():
        print(path)
