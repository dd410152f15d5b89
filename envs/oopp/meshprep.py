"""Turn a raw mesh into simulator files: decimate, scale, orient, centre, collide, write URDF.

Shared by the OmniObject3D importer and the ``pybullet_data`` meshes of the default library.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
import trimesh

from .meshio import atomic_save_png, atomic_write_text, box_inertia, urdf_text, write_compound_obj, write_textured_obj

MAX_FACES = 20_000  # paper appendix "Dataset details": meshes reduced to 20K faces
SIZE_RANGE = (0.04, 0.40)  # paper: keep objects whose dimensions lie between 4 cm and 40 cm


class MeshError(ValueError):
    """A mesh that cannot be turned into a simulator object (empty, broken, wrong size)."""


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (V-HACD prints its whole log)."""
    fd = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def load_mesh(path: Path) -> trimesh.Trimesh:
    """Load one mesh file as a single ``Trimesh``; raise ``MeshError`` naming ``path`` if unusable."""
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise MeshError(f"cannot read mesh {path}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"mesh {path} is empty (no faces)")
    if not np.isfinite(mesh.vertices).all():
        raise MeshError(f"mesh {path} has non-finite vertices")
    if float(mesh.extents.max()) <= 0:
        raise MeshError(f"mesh {path} is degenerate (zero extent)")
    return mesh


def _uv_and_image(mesh: trimesh.Trimesh):
    """``(uv [V,2] or None, image uint8 [H,W,3] or None, rgba)`` of a loaded mesh's visual."""
    vis = mesh.visual
    uv, image, rgba = None, None, (0.8, 0.8, 0.8, 1.0)
    if isinstance(vis, trimesh.visual.TextureVisuals):
        mat = vis.material
        img = getattr(mat, "image", None) or getattr(mat, "baseColorTexture", None)
        if vis.uv is not None and len(vis.uv) == len(mesh.vertices) and img is not None:
            uv, image = np.asarray(vis.uv, dtype=float), np.asarray(img.convert("RGB"))
        col = getattr(mat, "diffuse", None)
        if col is None:
            col = getattr(mat, "baseColorFactor", None)
        if col is not None:
            col = np.asarray(col, dtype=float).ravel()
            col = col / 255.0 if col.max() > 1.0 else col
            rgba = tuple(float(c) for c in col[:3]) + (1.0,)
    elif isinstance(vis, trimesh.visual.ColorVisuals) and vis.kind is not None:
        rgba = tuple(float(c) for c in vis.main_color[:3] / 255.0) + (1.0,)
    return uv, image, rgba


def decimate(mesh: trimesh.Trimesh, uv, max_faces: int = MAX_FACES):
    """Quadric decimation to ``<= max_faces``; UVs follow each new vertex's nearest old vertex."""
    if len(mesh.faces) <= max_faces:
        return mesh, uv
    simple = mesh.simplify_quadric_decimation(face_count=max_faces)
    if len(simple.faces) > max_faces:  # fast-simplification may overshoot by a few faces
        simple = simple.simplify_quadric_decimation(face_count=int(max_faces * 0.95))
    if uv is not None:
        from scipy.spatial import cKDTree

        _, idx = cKDTree(mesh.vertices).query(simple.vertices)
        uv = uv[idx]
    return simple, uv


def orient(mesh: trimesh.Trimesh, up: str) -> trimesh.Trimesh:
    """Rotate so the object rests upright: ``up`` is the mesh's up axis ('x','y','z','-y', ...) or
    'auto' (align the oriented bounding box, shortest side vertical: the flattest resting pose)."""
    if up == "auto":
        to_obb, ext = trimesh.bounds.oriented_bounds(mesh)
        mesh.apply_transform(to_obb)
        order = np.argsort(-np.asarray(ext))  # longest first, shortest becomes z
        perm = np.eye(4)
        perm[:3, :3] = np.eye(3)[order]
        if np.linalg.det(perm[:3, :3]) < 0:
            perm[1, :3] *= -1
        mesh.apply_transform(perm)
        return mesh
    axes = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}
    sign = -1.0 if up.startswith("-") else 1.0
    if up.lstrip("-") not in axes:
        raise ValueError(f"up axis must be 'auto', 'x', 'y', 'z' (optionally with '-'), got {up!r}")
    src = sign * np.asarray(axes[up.lstrip("-")], dtype=float)
    mesh.apply_transform(trimesh.geometry.align_vectors(src, [0, 0, 1]))
    return mesh


def collision_hulls(visual_obj: Path, out_obj: Path, resolution: int = 50_000) -> None:
    """Convex decomposition of ``visual_obj`` with PyBullet's V-HACD into ``out_obj``."""
    import pybullet as p

    log = out_obj.with_suffix(".vhacd.log")
    with _quiet_stdout():
        p.vhacd(str(visual_obj), str(out_obj), str(log), resolution=resolution, maxNumVerticesPerCH=32)
    log.unlink(missing_ok=True)
    if not out_obj.exists() or out_obj.stat().st_size == 0:
        raise MeshError(f"convex decomposition of {visual_obj} produced nothing")


def build_object_files(mesh: trimesh.Trimesh, out_dir: Path, name: str, scale: float, up: str = "auto",
                       collision_src: Path | None = None,
                       size_range=SIZE_RANGE, max_faces: int = MAX_FACES, density: float = 400.0,
                       rgba=None) -> dict:
    """Write ``visual.obj`` (+ texture), ``collision.obj`` and ``object.urdf`` into ``out_dir``.

    ``mesh`` is in its file units; ``scale`` converts to metres. Raises ``MeshError`` when the scaled
    object's largest dimension is outside ``size_range``. Returns a dict of the written files
    (relative names), ``size`` (extents in m), ``faces`` and ``rgba``.
    """
    uv, image, mesh_rgba = _uv_and_image(mesh)
    rgba = tuple(rgba) if rgba is not None else mesh_rgba
    mesh, uv = decimate(mesh, uv, max_faces)
    mesh = trimesh.Trimesh(mesh.vertices * scale, mesh.faces, process=False)
    before = mesh.vertices.copy()
    orient(mesh, up)
    transform = _fit_affine(before, mesh.vertices)
    centre = mesh.bounds.mean(0)
    mesh.apply_translation(-centre)
    size = mesh.extents
    if not (size_range[0] <= float(size.max()) <= size_range[1]):
        raise MeshError(f"{name}: largest dimension {size.max() * 100:.1f} cm outside "
                        f"[{size_range[0] * 100:.0f}, {size_range[1] * 100:.0f}] cm")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    texture = None
    if image is not None:
        texture = "texture.png"
        atomic_save_png(out_dir / texture, image)
    write_textured_obj(out_dir / "visual.obj", mesh.vertices, mesh.faces, uv, texture,
                       (1, 1, 1, 1) if texture else rgba)
    if collision_src is not None:
        col = load_mesh(collision_src)
        parts = col.split(only_watertight=False) if len(col.faces) < 50_000 else [col]
        hulls = []
        for part in parts:
            v = part.vertices * scale
            v = v @ transform[:3, :3].T + transform[:3, 3] - centre
            if len(v) >= 4:
                try:
                    hulls.append(trimesh.convex.convex_hull(v))
                except Exception:
                    continue
        if not hulls:
            raise MeshError(f"collision mesh {collision_src} has no usable convex piece")
        write_compound_obj(out_dir / "collision.obj", hulls)
    else:
        collision_hulls(out_dir / "visual.obj", out_dir / "collision.obj")
    mass = float(np.clip(density * np.prod(size) * 0.5, 0.02, 1.0))
    atomic_write_text(out_dir / "object.urdf", urdf_text(name, "visual.obj", "collision.obj", mass,
                                                         box_inertia(mass, size), (1, 1, 1, 1) if texture else rgba))
    return {"visual": "visual.obj", "collision": "collision.obj", "urdf": "object.urdf", "texture": texture,
            "size": [float(s) for s in size], "faces": int(len(mesh.faces)), "rgba": [float(c) for c in rgba]}


def _fit_affine(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform mapping ``src [V,3]`` onto ``dst [V,3]`` (least squares)."""
    a = np.c_[src, np.ones(len(src))]
    sol, *_ = np.linalg.lstsq(a, dst, rcond=None)
    t = np.eye(4)
    t[:3, :3] = sol[:3].T
    t[:3, 3] = sol[3]
    return t

