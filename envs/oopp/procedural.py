"""Procedural object classes of the embedded default library.

Each class is a ``ClassSpec``: a builder that turns a random generator and a scale factor into
coloured parts (trimesh pieces + colour slot), plus the words its descriptions are made of.
Class names follow paper Table 6 where a recognisable procedural shape exists. Units: metres,
z up; builders put the object's bottom near z = 0 (the library re-centres every instance).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import trimesh
from trimesh import creation, transformations

GROUPS = ("Food", "Daily-use", "Entertainment", "Others")

COLOURS = {
    "red": (200, 30, 35), "dark red": (120, 15, 25), "orange": (240, 130, 25), "yellow": (245, 210, 40),
    "golden": (215, 160, 60), "green": (60, 160, 60), "dark green": (30, 95, 40), "lime green": (160, 210, 60),
    "blue": (40, 90, 200), "light blue": (120, 180, 235), "navy": (25, 40, 100), "purple": (120, 60, 160),
    "pink": (240, 140, 170), "white": (240, 240, 235), "cream": (240, 225, 190), "beige": (215, 195, 150),
    "brown": (130, 80, 40), "dark brown": (75, 45, 25), "tan": (200, 160, 110), "gray": (130, 130, 135),
    "silver": (190, 195, 200), "black": (30, 30, 32), "teal": (30, 140, 140),
}

PATTERN_WORDS = {
    "plain": "", "striped": "with {c2} stripes", "spotted": "with {c2} spots",
    "checkered": "with a {c2} checkered pattern", "speckled": "speckled with {c2}",
}


@dataclass(frozen=True)
class ClassSpec:
    """One procedural class. ``palettes[k]`` lists colour names for colour slot ``k``.

    ``build(rng, scale)`` returns the parts ``[(trimesh.Trimesh, colour slot), ...]`` of one instance:
    ``rng`` is the instance's ``np.random.Generator`` and ``scale`` its dimensionless size factor
    (about 0.8 to 1.2) multiplying the class's nominal dimensions.
    """

    name: str
    group: str
    build: Callable[[np.random.Generator, float], list]
    palettes: tuple
    material: str
    finish: str
    shape: str
    use: str
    patterns: tuple = ("plain",)
    display: str = field(default="")

    @property
    def noun(self) -> str:
        return self.display or self.name.replace("_", " ")


# ---------------------------------------------------------------- primitive helpers (metres, z up)
def _on_floor(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Shift ``mesh`` in place along z so its lowest vertex sits at z = 0; returns it."""
    mesh.apply_translation([0, 0, -mesh.bounds[0, 2]])
    return mesh


def translated(mesh: trimesh.Trimesh, x=0.0, y=0.0, z=0.0) -> trimesh.Trimesh:
    """Move ``mesh`` in place by ``(x, y, z)`` metres; returns it."""
    mesh.apply_translation([x, y, z])
    return mesh


def rotated(mesh: trimesh.Trimesh, axis, angle) -> trimesh.Trimesh:
    """Rotate ``mesh`` in place by ``angle`` radians about ``axis`` (3-vector) through the origin; returns it."""
    mesh.apply_transform(transformations.rotation_matrix(angle, axis))
    return mesh


def ellipsoid(radius_x, radius_y=None, radius_z=None, subdivisions=2):
    """Icosphere ellipsoid, semi-axes (radius_x, radius_y, radius_z) metres (unset ones = radius_x), bottom at z=0."""
    mesh = creation.icosphere(subdivisions=subdivisions)
    mesh.apply_scale([radius_x, radius_y or radius_x, radius_z or radius_x])
    return _on_floor(mesh)


def cylinder(radius, height, sections=20):
    """Cylinder along z of ``radius`` and ``height`` metres with ``sections`` sides, bottom at z=0."""
    return _on_floor(creation.cylinder(radius=radius, height=height, sections=sections))


def centred_cylinder(radius, height, sections=20):
    """Cylinder along z of ``radius`` and ``height`` metres centred at the origin (for parts rotated before placing)."""
    return creation.cylinder(radius=radius, height=height, sections=sections)


def cuboid(size_x, size_y, size_z):
    """Axis-aligned box with edge lengths ``(size_x, size_y, size_z)`` metres, centred in x and y, bottom at z=0."""
    return _on_floor(creation.box(extents=[size_x, size_y, size_z]))


def cone(radius, height, sections=20):
    """Cone along z: base disc of ``radius`` metres at z=0, apex at z=``height``, ``sections`` sides."""
    return creation.cone(radius=radius, height=height, sections=sections)


def capsule(radius, length, axis="x"):
    """Capsule of ``radius`` and end-to-end ``length`` metres along x (z for any other ``axis``), bottom at z=0."""
    mesh = creation.capsule(height=max(length - 2 * radius, 1e-4), radius=radius, count=[12, 12])
    if axis == "x":
        rotated(mesh, [0, 1, 0], np.pi / 2)
    return _on_floor(mesh)


def lathe(profile, sections=24):
    """Solid of revolution about z of ``profile`` ``[P, 2]`` = [(radius, z), ...] metres, ``sections`` steps round."""
    return creation.revolve(np.asarray(profile, dtype=float), sections=sections)


def roughened(mesh: trimesh.Trimesh, rng, amplitude):
    """Push vertices in place radially by smooth noise of at most ``amplitude`` metres (potatoes), bottom at z=0."""
    offsets = mesh.vertices - mesh.vertices.mean(0)
    distance = np.linalg.norm(offsets, axis=1, keepdims=True) + 1e-9
    frequencies = rng.normal(size=(3, 3))
    noise = np.sin(offsets / distance @ frequencies).sum(1, keepdims=True) / 3.0
    mesh.vertices = mesh.vertices + offsets / distance * noise * amplitude
    return _on_floor(mesh)


def uniform(rng: np.random.Generator, low, high) -> float:
    """One draw from U[low, high) as a Python float."""
    return float(rng.uniform(low, high))


# ---------------------------------------------------------------- builders: (rng, scale) -> [(mesh, slot)]
def _apple(rng, scale):
    radius = 0.038 * scale
    return [(ellipsoid(radius, radius, radius * uniform(rng, 0.82, 0.95)), 0),
            (translated(cylinder(0.003, 0.015), 0, 0, radius * 1.6), 1)]


def _orange(rng, scale):
    radius = 0.037 * scale
    return [(ellipsoid(radius, radius, radius * uniform(rng, 0.9, 0.98), subdivisions=3), 0),
            (translated(cylinder(0.004, 0.004), 0, 0, 1.9 * radius), 1)]


def _banana(rng, scale):
    parts, n_segments, bend_radius = [], 7, 0.09 * scale
    bend = uniform(rng, 0.7, 1.1)
    for i in range(n_segments):
        angle = (i / (n_segments - 1) - 0.5) * bend
        radius = 0.017 * scale * (1.0 - 0.5 * abs(i / (n_segments - 1) - 0.5))
        parts.append((translated(ellipsoid(radius * 1.5, radius, radius), bend_radius * np.sin(angle),
                                 bend_radius * (1 - np.cos(angle)), 0), 0))
    stem_x = bend_radius * np.sin(0.5 * bend) + 0.01
    stem_y = bend_radius * (1 - np.cos(0.5 * bend))
    return parts + [(translated(cylinder(0.004, 0.012), stem_x, stem_y, 0.008), 1)]


def _pear(rng, scale):
    width = uniform(rng, 0.9, 1.1)
    profile = [(0, 0), (0.03 * width, 0.008), (0.036 * width, 0.03), (0.025 * width, 0.06), (0.018 * width, 0.08),
               (0.008, 0.095), (0, 0.097)]
    return [(lathe(np.array(profile) * scale), 0), (translated(cylinder(0.0025, 0.015), 0, 0, 0.095 * scale), 1)]


def _tomato(rng, scale):
    radius = 0.035 * scale
    return [(ellipsoid(radius, radius, radius * uniform(rng, 0.7, 0.85), subdivisions=3), 0),
            (translated(cone(0.012, 0.01, 6), 0, 0, radius * 1.45), 1)]


def _lemon(rng, scale):
    radius = 0.027 * scale
    elongation = uniform(rng, 1.25, 1.5)
    return [(ellipsoid(radius * elongation, radius, radius), 0),
            (translated(ellipsoid(0.006, 0.005, 0.005), radius * elongation - 0.003, 0, radius - 0.005), 0),
            (translated(ellipsoid(0.006, 0.005, 0.005), -radius * elongation - 0.006, 0, radius - 0.005), 0)]


def _peach(rng, scale):
    radius = 0.036 * scale
    return [(ellipsoid(radius, radius * uniform(rng, 0.9, 1.0), radius * 0.95), 0),
            (translated(ellipsoid(0.006, 0.01, 0.003), 0.01, 0, 1.85 * radius), 1)]


def _carrot(rng, scale):
    length, radius = 0.13 * scale * uniform(rng, 0.85, 1.1), 0.016 * scale
    body = rotated(cone(radius, length, 16), [0, 1, 0], np.pi / 2)
    body = _on_floor(body)
    leaves = [(translated(rotated(cylinder(0.003, 0.04), [0, 1, 0], -np.pi / 2 + tilt), 0.002, 0, radius), 1)
              for tilt in (0.0, 0.3, -0.3)]
    return [(body, 0)] + leaves


def _corn(rng, scale):
    length, radius = 0.15 * scale, 0.022 * scale * uniform(rng, 0.9, 1.1)
    return [(capsule(radius, length), 0),
            (translated(cuboid(0.05 * scale, 0.03 * scale, 0.004), -length / 2 - 0.01, 0, 0.008), 1)]


def _egg(rng, scale):
    radius = 0.022 * scale
    return [(ellipsoid(radius * uniform(rng, 1.25, 1.4), radius, radius), 0)]


def _donut(rng, scale):
    ring_radius = 0.035 * scale
    ring = creation.torus(major_radius=ring_radius, minor_radius=ring_radius * uniform(rng, 0.38, 0.48),
                          major_sections=24, minor_sections=12)
    return [(_on_floor(ring), 0)]


def _cake(rng, scale):
    radius, height = 0.045 * scale, 0.045 * scale * uniform(rng, 0.8, 1.2)
    return [(cylinder(radius, height), 0), (translated(cylinder(radius * 1.02, 0.008), 0, 0, height), 1),
            (translated(ellipsoid(0.009), 0, 0, height + 0.007), 2)]


def _bread(rng, scale):
    length, width, height = 0.14 * scale * uniform(rng, 0.8, 1.1), 0.075 * scale, 0.045 * scale
    crust = translated(_on_floor(rotated(centred_cylinder(width / 2, length, 20), [0, 1, 0], np.pi / 2)),
                       0, 0, height * 0.5)
    return [(cuboid(length, width, height), 0), (crust, 1)]


def _mushroom(rng, scale):
    cap_radius = 0.035 * scale * uniform(rng, 0.85, 1.15)
    stem_height = 0.035 * scale
    return [(cylinder(0.012 * scale, stem_height), 1),
            (translated(ellipsoid(cap_radius, cap_radius, cap_radius * 0.55), 0, 0, stem_height * 0.8), 0)]


def _strawberry(rng, scale):
    radius = 0.022 * scale
    body = translated(rotated(cone(radius, 0.045 * scale, 16), [1, 0, 0], np.pi), 0, 0, 0.045 * scale)
    return [(_on_floor(body), 0), (translated(ellipsoid(radius, radius, radius * 0.6), 0, 0, 0.032 * scale), 0),
            (translated(cone(radius * 0.8, 0.006, 6), 0, 0, 0.045 * scale), 1)]


def _cucumber(rng, scale):
    return [(capsule(0.02 * scale * uniform(rng, 0.85, 1.15), 0.17 * scale), 0)]


def _potato(rng, scale):
    radius = 0.035 * scale
    return [(roughened(ellipsoid(radius * uniform(rng, 1.2, 1.5), radius, radius * 0.8), rng, 0.006), 0)]


def _sweet_potato(rng, scale):
    radius = 0.028 * scale
    tuber = ellipsoid(radius * uniform(rng, 2.0, 2.5), radius, radius * 0.85)
    return [(roughened(tuber, rng, 0.005), 0)]


def _onion(rng, scale):
    radius = 0.035 * scale
    return [(ellipsoid(radius, radius, radius * 0.9), 0), (translated(cone(0.01, 0.02, 10), 0, 0, 1.7 * radius), 0)]


def _garlic(rng, scale):
    radius = 0.028 * scale
    return [(ellipsoid(radius, radius, radius * 0.8), 0), (translated(cone(0.009, 0.018, 10), 0, 0, 1.5 * radius), 0)]


def _cherry(rng, scale):
    radius = 0.013 * scale
    offset = radius * uniform(rng, 1.1, 1.5)
    return [(translated(ellipsoid(radius), -offset, 0, 0), 0), (translated(ellipsoid(radius), offset, 0, 0), 0),
            (translated(rotated(centred_cylinder(0.0015, 0.035), [0, 1, 0], 0.5),
                        -offset / 2, 0, 2 * radius + 0.012), 1),
            (translated(rotated(centred_cylinder(0.0015, 0.035), [0, 1, 0], -0.5),
                        offset / 2, 0, 2 * radius + 0.012), 1)]


def _sausage(rng, scale):
    return [(capsule(0.014 * scale, 0.12 * scale * uniform(rng, 0.8, 1.2)), 0)]


def _cheese(rng, scale):
    length, height = 0.09 * scale * uniform(rng, 0.8, 1.2), 0.045 * scale
    triangle = np.array([(0, 0), (length, -length * 0.3), (length, length * 0.3)])
    corners = np.concatenate([np.c_[triangle, np.zeros(3)], np.c_[triangle, np.full(3, height)]])
    return [(trimesh.convex.convex_hull(corners - [length / 2, 0, 0]), 0)]


def _pizza(rng, scale):
    radius = 0.07 * scale
    parts = [(cylinder(radius, 0.012), 0), (translated(cylinder(radius * 0.9, 0.003), 0, 0, 0.012), 1)]
    for _ in range(int(rng.integers(4, 7))):
        angle, distance = uniform(rng, 0, 2 * np.pi), uniform(rng, 0.2, 0.7) * radius
        parts.append((translated(cylinder(0.011, 0.003, 12), distance * np.cos(angle), distance * np.sin(angle),
                                 0.014), 2))
    return parts


def _mango(rng, scale):
    radius = 0.035 * scale
    return [(rotated(ellipsoid(radius * 1.35, radius * 0.9, radius * 0.8), [0, 0, 1], uniform(rng, -0.3, 0.3)), 0)]


def _kiwifruit(rng, scale):
    radius = 0.027 * scale
    return [(ellipsoid(radius * uniform(rng, 1.2, 1.35), radius, radius * 0.95), 0)]


def _waffle(rng, scale):
    side = 0.1 * scale * uniform(rng, 0.9, 1.1)
    return [(cuboid(side, side, 0.015 * scale), 0)]


def _biscuit(rng, scale):
    if rng.random() < 0.5:
        return [(cylinder(0.035 * scale, 0.01 * scale), 0)]
    return [(cuboid(0.06 * scale, 0.05 * scale, 0.01 * scale), 0)]


def _steamed_bun(rng, scale):
    radius = 0.04 * scale
    return [(ellipsoid(radius, radius, radius * uniform(rng, 0.55, 0.7)), 0)]


def _coconut(rng, scale):
    radius = 0.055 * scale
    return [(ellipsoid(radius, radius, radius * uniform(rng, 0.85, 1.0)), 0)]


def _bottle(rng, scale):
    radius, height = 0.03 * scale * uniform(rng, 0.8, 1.1), 0.17 * scale * uniform(rng, 0.85, 1.1)
    profile = [(0, 0), (radius, 0), (radius, 0.65 * height), (0.35 * radius, 0.85 * height), (0.35 * radius, height),
               (0, height)]
    return [(lathe(profile), 0), (translated(cylinder(0.4 * radius, 0.02), 0, 0, height), 1)]


def _cup(rng, scale):
    radius, height = 0.035 * scale, 0.08 * scale * uniform(rng, 0.85, 1.15)
    base_ratio = uniform(rng, 0.7, 0.9)
    profile = [(0, 0), (radius * base_ratio, 0), (radius, height), (radius - 0.004, height),
               (radius * base_ratio - 0.004, 0.006), (0, 0.006)]
    return [(lathe(profile), 0)]


def _bowl(rng, scale):
    radius, height = 0.065 * scale * uniform(rng, 0.9, 1.1), 0.05 * scale * uniform(rng, 0.8, 1.2)
    profile = [(0, 0), (0.45 * radius, 0), (0.85 * radius, 0.5 * height), (radius, height), (radius - 0.005, height),
               (0.8 * radius, 0.5 * height), (0.4 * radius, 0.006), (0, 0.006)]
    return [(lathe(profile, 28), 0)]


def _dish(rng, scale):
    radius = 0.09 * scale * uniform(rng, 0.9, 1.1)
    profile = [(0, 0), (0.6 * radius, 0), (radius, 0.015), (radius - 0.004, 0.017), (0.6 * radius, 0.005), (0, 0.005)]
    return [(lathe(profile, 32), 0)]


def _book(rng, scale):
    length, width, thickness = (0.2 * scale * uniform(rng, 0.85, 1.1), 0.14 * scale * uniform(rng, 0.85, 1.1),
                                0.03 * scale * uniform(rng, 0.6, 1.4))
    return [(cuboid(length, width, 0.003), 0), (translated(cuboid(length, width, 0.003), 0, 0, thickness - 0.003), 0),
            (translated(cuboid(length - 0.006, width - 0.006, thickness - 0.006), 0.003, 0, 0.003), 1),
            (translated(cuboid(0.003, width, thickness), -length / 2, 0, 0), 0)]


def _battery(rng, scale):
    radius, length = 0.009 * scale * uniform(rng, 0.9, 1.5), 0.05 * scale
    return [(rotated(centred_cylinder(radius, length), [0, 1, 0], np.pi / 2), 0),
            (translated(rotated(centred_cylinder(radius * 0.4, 0.003), [0, 1, 0], np.pi / 2),
                        length / 2 + 0.0015, 0, 0), 1)]


def _candle(rng, scale):
    radius, height = 0.025 * scale * uniform(rng, 0.8, 1.2), 0.08 * scale * uniform(rng, 0.7, 1.3)
    return [(cylinder(radius, height), 0), (translated(cylinder(0.0015, 0.012), 0, 0, height), 1)]


def _calculator(rng, scale):
    length, width = 0.14 * scale, 0.08 * scale * uniform(rng, 0.9, 1.1)
    parts = [(cuboid(length, width, 0.012), 0),
             (translated(cuboid(0.03, width * 0.7, 0.002), length * 0.33, 0, 0.012), 1)]
    for column in range(4):
        for row in range(3):
            parts.append((translated(cuboid(0.012, 0.012, 0.003), -length * 0.35 + column * 0.022, (row - 1) * 0.02,
                                     0.012), 2))
    return parts


def _medicine_bottle(rng, scale):
    radius, height = 0.02 * scale * uniform(rng, 0.85, 1.15), 0.07 * scale * uniform(rng, 0.85, 1.2)
    return [(cylinder(radius, height), 0), (translated(cylinder(radius * 1.05, 0.018), 0, 0, height), 1)]


def _canned_beverage(rng, scale):
    radius, height = 0.033 * scale, 0.12 * scale * uniform(rng, 0.75, 1.05)
    profile = [(0, 0), (0.85 * radius, 0), (radius, 0.01), (radius, height - 0.01), (0.85 * radius, height),
               (0, height)]
    return [(lathe(profile), 0)]


def _teapot(rng, scale):
    radius = 0.05 * scale
    handle = _on_floor(creation.torus(0.025 * scale, 0.005, major_sections=16, minor_sections=8))
    return [(ellipsoid(radius, radius, radius * 0.8), 0),
            (translated(cylinder(radius * 0.4, 0.015), 0, 0, 1.55 * radius), 1),
            (translated(rotated(centred_cylinder(0.008, 0.05), [0, 1, 0], 0.8), radius + 0.01, 0, 0.4 * radius), 0),
            (translated(rotated(handle, [1, 0, 0], np.pi / 2), -radius - 0.005, 0.0, 0.3 * radius), 0)]


def _tissue(rng, scale):
    length, width, height = 0.2 * scale * uniform(rng, 0.8, 1.1), 0.11 * scale, 0.07 * scale * uniform(rng, 0.8, 1.3)
    return [(cuboid(length, width, height), 0), (translated(ellipsoid(0.03, 0.02, 0.012), 0, 0, height - 0.005), 1)]


def _kettle(rng, scale):
    radius, height = 0.055 * scale, 0.11 * scale * uniform(rng, 0.9, 1.1)
    profile = [(0, 0), (radius, 0), (radius * 0.95, height * 0.8), (radius * 0.5, height), (0, height)]
    return [(lathe(profile), 0), (translated(cuboid(0.012, 0.06 * scale, 0.012), 0, 0, height + 0.02), 1),
            (translated(cuboid(0.012, 0.012, 0.03), 0, 0.025 * scale, height - 0.005), 1),
            (translated(cuboid(0.012, 0.012, 0.03), 0, -0.025 * scale, height - 0.005), 1),
            (translated(rotated(centred_cylinder(0.007, 0.05), [0, 1, 0], 0.9), radius + 0.012, 0, 0.5 * height), 0)]


def _vase(rng, scale):
    radius, height = 0.04 * scale * uniform(rng, 0.8, 1.2), 0.17 * scale * uniform(rng, 0.8, 1.2)
    neck_ratio = uniform(rng, 0.35, 0.6)
    profile = [(0, 0), (0.7 * radius, 0), (radius, 0.35 * height), (neck_ratio * radius, 0.8 * height),
               (0.6 * radius, height), (0, height)]
    return [(lathe(profile), 0)]


def _glasses_case(rng, scale):
    return [(ellipsoid(0.08 * scale, 0.03 * scale * uniform(rng, 0.9, 1.1), 0.022 * scale), 0)]


def _power_strip(rng, scale):
    length = 0.22 * scale * uniform(rng, 0.8, 1.1)
    parts = [(cuboid(length, 0.05 * scale, 0.035 * scale), 0)]
    n_sockets = int(rng.integers(3, 6))
    for i in range(n_sockets):
        parts.append((translated(cuboid(0.02, 0.02, 0.002), -length / 2 + (i + 0.5) * length / n_sockets, 0,
                                 0.035 * scale), 1))
    return parts


def _tape_measure(rng, scale):
    radius = 0.033 * scale
    return [(cylinder(radius, 0.03 * scale, 24), 0), (translated(cuboid(0.02, 0.025 * scale, 0.006), radius, 0, 0), 1)]


def _speaker(rng, scale):
    height = 0.15 * scale * uniform(rng, 0.8, 1.1)
    return [(cuboid(0.1 * scale, 0.09 * scale, height), 0),
            (translated(rotated(centred_cylinder(0.03 * scale, 0.004), [0, 1, 0], np.pi / 2),
                        0.05 * scale, 0, height * 0.35), 1)]


def _hammer(rng, scale):
    length = 0.2 * scale * uniform(rng, 0.9, 1.1)
    return [(translated(cuboid(length, 0.022, 0.02), 0, 0, 0.004), 1),
            (translated(cuboid(0.03, 0.09 * scale, 0.028), length / 2, 0, 0), 0)]


def _spanner(rng, scale):
    length = 0.16 * scale * uniform(rng, 0.85, 1.15)
    return [(cuboid(length, 0.018, 0.006), 0), (translated(cylinder(0.017, 0.007), length / 2, 0, 0), 0),
            (translated(cylinder(0.014, 0.007), -length / 2, 0, 0), 0)]


def _wallet(rng, scale):
    return [(cuboid(0.11 * scale, 0.09 * scale * uniform(rng, 0.8, 1.0), 0.02 * scale * uniform(rng, 0.7, 1.3)), 0)]


def _soap(rng, scale):
    return [(ellipsoid(0.045 * scale, 0.03 * scale * uniform(rng, 0.9, 1.1), 0.015 * scale), 0)]


def _shampoo(rng, scale):
    width, height = 0.065 * scale, 0.16 * scale * uniform(rng, 0.85, 1.1)
    return [(cuboid(width, width * 0.55, height), 0), (translated(cylinder(0.013, 0.025), 0, 0, height), 1)]


def _toothpaste(rng, scale):
    length = 0.16 * scale * uniform(rng, 0.85, 1.1)
    return [(ellipsoid(length / 2, 0.022 * scale, 0.014 * scale), 0),
            (translated(rotated(centred_cylinder(0.01, 0.02), [0, 1, 0], np.pi / 2),
                        length / 2 + 0.005, 0, 0.014 * scale), 1)]


def _mouse(rng, scale):
    return [(ellipsoid(0.055 * scale, 0.032 * scale * uniform(rng, 0.9, 1.1), 0.02 * scale), 0),
            (translated(cuboid(0.01, 0.004, 0.004), 0.03 * scale, 0, 0.033 * scale), 1)]


def _fork(rng, scale):
    length = 0.17 * scale * uniform(rng, 0.9, 1.1)
    parts = [(cuboid(length * 0.65, 0.014, 0.004), 0), (translated(cuboid(0.02, 0.025, 0.004), length * 0.33, 0, 0), 0)]
    for tine in range(4):
        parts.append((translated(cuboid(length * 0.25, 0.003, 0.004), length * 0.33 + length * 0.125,
                                 (tine - 1.5) * 0.007, 0), 0))
    return parts


def _toy_car(rng, scale):
    length, width = 0.1 * scale * uniform(rng, 0.9, 1.2), 0.05 * scale
    parts = [(translated(cuboid(length, width, 0.025 * scale), 0, 0, 0.008), 0),
             (translated(cuboid(length * 0.5, width * 0.9, 0.02 * scale), -length * 0.05, 0, 0.008 + 0.025 * scale), 1)]
    for wheel_x in (-0.32 * length, 0.32 * length):
        for wheel_y in (-width / 2, width / 2):
            wheel = rotated(centred_cylinder(0.012 * scale, 0.01), [1, 0, 0], np.pi / 2)
            parts.append((translated(wheel, wheel_x, wheel_y, 0), 2))
    return parts


def _toy_bus(rng, scale):
    length, width, height = 0.16 * scale * uniform(rng, 0.9, 1.1), 0.055 * scale, 0.055 * scale
    parts = [(translated(cuboid(length, width, height), 0, 0, 0.008), 0),
             (translated(cuboid(length * 0.9, width * 1.01, 0.015), 0, 0, 0.008 + height * 0.55), 1)]
    for wheel_x in (-0.33 * length, 0.33 * length):
        for wheel_y in (-width / 2, width / 2):
            wheel = rotated(centred_cylinder(0.012 * scale, 0.01), [1, 0, 0], np.pi / 2)
            parts.append((translated(wheel, wheel_x, wheel_y, 0), 2))
    return parts


def _toy_boat(rng, scale):
    length, width = 0.13 * scale * uniform(rng, 0.9, 1.1), 0.05 * scale
    corners = np.array([[-length / 2, -width / 2, 0.02], [-length / 2, width / 2, 0.02],
                        [length * 0.3, -width / 2, 0.02], [length * 0.3, width / 2, 0.02], [length / 2, 0, 0.02],
                        [-length / 2 + 0.01, -width / 3, 0], [-length / 2 + 0.01, width / 3, 0],
                        [length * 0.3, -width / 3, 0], [length * 0.3, width / 3, 0],
                        [length / 2 - 0.01, 0, 0.004]]) * [1, 1, scale]
    hull = trimesh.convex.convex_hull(corners)
    return [(hull, 0), (translated(cuboid(length * 0.3, width * 0.6, 0.03 * scale), -length * 0.1, 0, 0.02 * scale), 1)]


def _toy_plane(rng, scale):
    length = 0.14 * scale * uniform(rng, 0.9, 1.1)
    return [(translated(capsule(0.012 * scale, length), 0, 0, 0.004), 0),
            (translated(cuboid(0.03 * scale, length * 0.9, 0.004), 0, 0, 0.014 * scale), 1),
            (translated(cuboid(0.015 * scale, length * 0.35, 0.004), -length * 0.42, 0, 0.014 * scale), 1),
            (translated(cuboid(0.015 * scale, 0.004, 0.025 * scale), -length * 0.42, 0, 0.014 * scale), 1)]


def _rubik_cube(rng, scale):
    side = 0.057 * scale * uniform(rng, 0.9, 1.1)
    return [(cuboid(side, side, side), 0)]


def _dice(rng, scale):
    side = 0.03 * scale * uniform(rng, 0.8, 1.3)
    return [(cuboid(side, side, side), 0)]


def _ball(rng, scale):
    return [(ellipsoid(0.04 * scale * uniform(rng, 0.8, 1.2), subdivisions=3), 0)]


def _chess(rng, scale):
    height = 0.07 * scale * uniform(rng, 0.9, 1.2)
    profile = [(0, 0), (0.018, 0), (0.018, 0.006), (0.01, 0.012), (0.006, 0.6 * height), (0.011, 0.65 * height),
               (0.004, 0.7 * height), (0, 0.7 * height)]
    return [(lathe(np.array(profile) * [scale, 1]), 0), (translated(ellipsoid(0.011 * scale), 0, 0, 0.66 * height), 0)]


def _drum(rng, scale):
    radius, height = 0.055 * scale, 0.06 * scale * uniform(rng, 0.8, 1.2)
    return [(cylinder(radius, height), 0), (translated(cylinder(radius * 1.03, 0.006), 0, 0, height - 0.003), 1),
            (cylinder(radius * 1.03, 0.006), 1)]


def _whistle(rng, scale):
    radius = 0.014 * scale
    return [(rotated(centred_cylinder(radius, 0.022, 16), [1, 0, 0], np.pi / 2), 0),
            (translated(cuboid(0.035 * scale, 0.016, 0.012), 0.02 * scale, 0, -0.006), 0)]


def _timer(rng, scale):
    height = 0.1 * scale * uniform(rng, 0.9, 1.1)
    profile = [(0, 0), (0.03, 0), (0.028, 0.1 * height), (0.006, 0.5 * height), (0.028, 0.9 * height), (0.03, height),
               (0, height)]
    return [(lathe(np.array(profile) * [scale, 1]), 0), (cylinder(0.035 * scale, 0.008), 1),
            (translated(cylinder(0.035 * scale, 0.008), 0, 0, height - 0.008), 1)]


def _remote_control(rng, scale):
    length = 0.17 * scale * uniform(rng, 0.9, 1.1)
    parts = [(cuboid(length, 0.045 * scale, 0.02), 0)]
    for i in range(5):
        parts.append((translated(cuboid(0.012, 0.012, 0.003), -length * 0.35 + i * length * 0.16, 0, 0.02), 1))
    return parts


def _table_tennis_bat(rng, scale):
    radius = 0.075 * scale * uniform(rng, 0.95, 1.05)
    return [(cylinder(radius, 0.008), 0),
            (translated(cuboid(0.09 * scale, 0.025, 0.02), -radius - 0.035 * scale, 0, 0), 1)]


def _box(rng, scale):
    length, width, height = (0.1 * scale * uniform(rng, 0.8, 1.3), 0.08 * scale * uniform(rng, 0.8, 1.2),
                             0.07 * scale * uniform(rng, 0.7, 1.2))
    return [(cuboid(length, width, height), 0), (translated(cuboid(0.02, width * 1.01, 0.002), 0, 0, height), 1)]


def _package(rng, scale):
    length, width, height = 0.15 * scale * uniform(rng, 0.8, 1.2), 0.1 * scale, 0.05 * scale * uniform(rng, 0.8, 1.3)
    return [(cuboid(length, width, height), 0), (translated(cuboid(0.05, 0.035, 0.002), 0.02, 0.01, height), 1)]


def _dumbbell(rng, scale):
    bar_length = 0.16 * scale * uniform(rng, 0.9, 1.1)
    weight_radius = 0.03 * scale * uniform(rng, 0.85, 1.15)
    bar = rotated(centred_cylinder(0.01, bar_length), [0, 1, 0], np.pi / 2)
    weights = [(translated(rotated(centred_cylinder(weight_radius, 0.035 * scale), [0, 1, 0], np.pi / 2),
                           end_x, 0, 0), 0)
               for end_x in (-bar_length / 2, bar_length / 2)]
    return [(bar, 1)] + weights


def _flower_pot(rng, scale):
    radius, height = 0.05 * scale * uniform(rng, 0.85, 1.15), 0.08 * scale * uniform(rng, 0.85, 1.15)
    profile = [(0, 0), (0.75 * radius, 0), (radius, height), (radius * 1.08, height), (radius * 1.08, height + 0.01),
               (0, height + 0.01)]
    return [(lathe(profile), 0), (translated(cylinder(radius * 0.95, 0.002), 0, 0, height + 0.01), 1)]


def _red_wine_glass(rng, scale):
    height = 0.17 * scale * uniform(rng, 0.9, 1.1)
    profile = [(0, 0), (0.035, 0), (0.035, 0.004), (0.005, 0.008), (0.004, 0.45 * height), (0.03, 0.6 * height),
               (0.037, 0.8 * height), (0.03, height), (0, height)]
    return [(lathe(np.array(profile) * [scale, 1]), 0)]


def _brush(rng, scale):
    length = 0.18 * scale * uniform(rng, 0.9, 1.1)
    return [(translated(cuboid(length, 0.03, 0.015), 0, 0, 0.02), 0),
            (translated(cuboid(0.06 * scale, 0.04, 0.02), length * 0.3, 0, 0), 1)]


def _magnet(rng, scale):
    arm_length, thickness = 0.06 * scale * uniform(rng, 0.9, 1.1), 0.015
    return [(translated(cuboid(thickness, arm_length, thickness), -arm_length / 2, 0, 0), 0),
            (translated(cuboid(arm_length, thickness, thickness), 0, arm_length / 2 - thickness / 2, 0), 0),
            (translated(cuboid(arm_length, thickness, thickness), 0, -arm_length / 2 + thickness / 2, 0), 0),
            (translated(cuboid(0.015, thickness, thickness),
                        arm_length / 2 + 0.007, arm_length / 2 - thickness / 2, 0), 1),
            (translated(cuboid(0.015, thickness, thickness),
                        arm_length / 2 + 0.007, -arm_length / 2 + thickness / 2, 0), 1)]


def _plant(rng, scale):
    pot_radius = 0.035 * scale
    parts = [(cylinder(pot_radius, 0.05 * scale), 0)]
    for _ in range(int(rng.integers(3, 6))):
        angle = uniform(rng, 0, 2 * np.pi)
        parts.append((translated(ellipsoid(0.018 * scale, 0.01 * scale, 0.03 * scale), 0.015 * np.cos(angle),
                                 0.015 * np.sin(angle), 0.045 * scale + uniform(rng, 0, 0.02)), 1))
    return parts


def _house(rng, scale):
    length, width, height = 0.1 * scale * uniform(rng, 0.9, 1.2), 0.07 * scale, 0.06 * scale
    roof = trimesh.convex.convex_hull(np.array([[-length / 2, -width / 2, 0], [length / 2, -width / 2, 0],
                                                [-length / 2, width / 2, 0], [length / 2, width / 2, 0],
                                                [-length / 2, 0, 0.04 * scale], [length / 2, 0, 0.04 * scale]]))
    return [(cuboid(length, width, height), 0), (translated(roof, 0, 0, height), 1)]


def _conch(rng, scale):
    length = 0.1 * scale * uniform(rng, 0.9, 1.1)
    body = _on_floor(rotated(cone(0.035 * scale, length, 16), [0, 1, 0], np.pi / 2))
    return [(body, 0), (translated(ellipsoid(0.035 * scale, 0.03 * scale, 0.03 * scale), -length / 2 + 0.01, 0, 0), 0)]


def _lotus_root(rng, scale):
    parts, start_x = [], 0.0
    for _ in range(int(rng.integers(2, 4))):
        length = 0.07 * scale * uniform(rng, 0.8, 1.2)
        parts.append((translated(capsule(0.022 * scale, length), start_x + length / 2, 0, 0), 0))
        start_x += length - 0.01
    return parts


def _spec(name, group, build, palettes, material, finish, shape, use, patterns=("plain",), display=""):
    """A ``ClassSpec`` with palettes and patterns frozen into tuples."""
    return ClassSpec(name, group, build, tuple(tuple(p) for p in palettes), material, finish, shape, use,
                     tuple(patterns), display)


_FOOD, _DAILY_USE, _ENTERTAINMENT, _OTHERS = GROUPS
CLASS_SPECS: tuple[ClassSpec, ...] = (
    # Food
    _spec("apple", _FOOD, _apple, [["red", "green", "yellow"], ["brown"]], "fruit skin", "glossy", "round with a short stem", "It is a fruit that can be eaten raw or baked into a pie.", ["plain", "speckled"]),
    _spec("orange", _FOOD, _orange, [["orange"], ["green"]], "dimpled peel", "matte", "spherical", "It is a citrus fruit that is peeled before eating or squeezed for juice.", ["plain", "speckled"]),
    _spec("banana", _FOOD, _banana, [["yellow", "lime green"], ["brown"]], "soft peel", "matte", "long and curved", "It is a sweet fruit that is peeled and eaten as a snack.", ["plain", "spotted"]),
    _spec("pear", _FOOD, _pear, [["green", "yellow", "lime green"], ["brown"]], "thin skin", "smooth", "bell-shaped with a narrow top", "It is a juicy fruit eaten fresh.", ["plain", "speckled"]),
    _spec("tomato", _FOOD, _tomato, [["red", "orange", "yellow"], ["green"]], "thin skin", "glossy", "round and slightly flattened", "It is used in salads and sauces."),
    _spec("lemon", _FOOD, _lemon, [["yellow", "lime green"]], "waxy peel", "glossy", "oval with pointed ends", "Its sour juice flavours drinks and dishes.", ["plain", "speckled"]),
    _spec("peach", _FOOD, _peach, [["pink", "orange", "yellow"], ["green"]], "fuzzy skin", "matte", "round with a soft crease", "It is a sweet stone fruit."),
    _spec("carrot", _FOOD, _carrot, [["orange"], ["green"]], "root vegetable", "matte", "long and tapering", "It is a vegetable eaten raw or cooked.", ["plain", "striped"]),
    _spec("corn", _FOOD, _corn, [["yellow", "golden"], ["green"]], "kernels", "glossy", "a long cob", "It is boiled or grilled and eaten off the cob.", ["checkered", "speckled"]),
    _spec("egg", _FOOD, _egg, [["white", "cream", "tan"]], "eggshell", "smooth", "oval", "It is cooked for breakfast or used in baking.", ["plain", "speckled"]),
    _spec("donut", _FOOD, _donut, [["pink", "brown", "golden", "white"]], "fried dough with icing", "glossy", "a ring with a hole in the middle", "It is a sweet pastry eaten as a treat.", ["plain", "speckled"]),
    _spec("cake", _FOOD, _cake, [["white", "pink", "brown", "cream"], ["white", "pink", "brown"], ["red"]], "sponge and cream", "soft", "a round cylinder with frosting on top", "It is served in slices at birthdays and parties.", ["plain", "striped"]),
    _spec("bread", _FOOD, _bread, [["golden", "tan", "brown"], ["brown", "golden"]], "baked dough", "matte", "a loaf with a rounded top", "It is sliced for sandwiches and toast."),
    _spec("mushroom", _FOOD, _mushroom, [["brown", "red", "white", "beige"], ["white", "cream"]], "soft flesh", "matte", "a cap on a short stem", "It is cooked in soups and stir-fries.", ["plain", "spotted"]),
    _spec("strawberry", _FOOD, _strawberry, [["red", "dark red"], ["green"]], "juicy flesh", "glossy", "a small cone with leaves on top", "It is a sweet berry eaten fresh or in desserts.", ["speckled"]),
    _spec("cucumber", _FOOD, _cucumber, [["green", "dark green"]], "waxy skin", "glossy", "long and cylindrical", "It is sliced into salads.", ["plain", "striped"]),
    _spec("potato", _FOOD, _potato, [["tan", "brown", "red", "beige"]], "earthy skin", "matte", "lumpy and oval", "It is boiled, fried or mashed.", ["plain", "speckled"]),
    _spec("sweet_potato", _FOOD, _sweet_potato, [["purple", "red", "brown"]], "earthy skin", "matte", "long, lumpy and tapered", "It is roasted or baked and tastes sweet.", ["plain", "speckled"]),
    _spec("onion", _FOOD, _onion, [["purple", "white", "golden"]], "papery skin", "glossy", "round with a pointed top", "It is chopped to flavour cooking.", ["plain", "striped"]),
    _spec("garlic", _FOOD, _garlic, [["white", "cream"]], "papery skin", "matte", "a round bulb with a pointed top", "Its cloves are crushed to flavour food.", ["plain", "striped"]),
    _spec("cherry", _FOOD, _cherry, [["red", "dark red"], ["green", "brown"]], "fruit skin", "glossy", "two small spheres joined by stems", "It is a small sweet fruit with a stone."),
    _spec("sausage", _FOOD, _sausage, [["brown", "red", "dark red", "pink"]], "cooked meat", "glossy", "a long rounded cylinder", "It is grilled or fried and eaten in a bun.", ["plain", "speckled"]),
    _spec("cheese", _FOOD, _cheese, [["yellow", "orange", "cream"]], "dairy", "matte", "a triangular wedge", "It is sliced onto bread and crackers.", ["plain", "spotted"]),
    _spec("pizza", _FOOD, _pizza, [["golden", "tan"], ["red", "orange"], ["dark red", "brown"]], "baked dough and sauce", "matte", "a flat round disc with toppings", "It is cut into slices and shared.", ["plain", "speckled"]),
    _spec("mango", _FOOD, _mango, [["green", "orange", "yellow", "red"]], "smooth skin", "glossy", "a rounded oval", "It is a tropical fruit with sweet orange flesh.", ["plain", "speckled"]),
    _spec("kiwifruit", _FOOD, _kiwifruit, [["brown", "tan"]], "fuzzy skin", "matte", "a small oval", "Its green flesh is eaten with a spoon.", ["speckled"]),
    _spec("waffle", _FOOD, _waffle, [["golden", "tan"]], "crisp batter", "matte", "a flat square grid", "It is eaten for breakfast with syrup.", ["checkered"]),
    _spec("biscuit", _FOOD, _biscuit, [["tan", "golden", "brown"]], "baked dough", "matte", "flat and thin", "It is a crunchy snack served with tea.", ["plain", "speckled"]),
    _spec("steamed_bun", _FOOD, _steamed_bun, [["white", "cream"]], "soft dough", "matte", "a soft dome", "It is steamed and often filled with meat or beans.", display="steamed bun"),
    _spec("coconut", _FOOD, _coconut, [["brown", "dark brown"]], "hairy husk", "matte", "a large round nut", "It holds coconut water and white flesh.", ["speckled"]),
    # Daily-use
    _spec("bottle", _DAILY_USE, _bottle, [["blue", "green", "white", "light blue", "teal"], ["white", "black", "red", "blue"]], "plastic", "glossy", "a tall cylinder with a narrow neck", "It holds water or other drinks.", ["plain", "striped"]),
    _spec("cup", _DAILY_USE, _cup, [["white", "red", "blue", "yellow", "green"]], "ceramic", "glossy", "an open cylinder that widens at the top", "It is used for drinking tea, coffee or water.", ["plain", "striped", "spotted"]),
    _spec("bowl", _DAILY_USE, _bowl, [["white", "blue", "green", "cream", "red"]], "porcelain", "glossy", "round and deep with an open top", "It holds soup, rice or cereal.", ["plain", "striped"]),
    _spec("dish", _DAILY_USE, _dish, [["white", "cream", "light blue", "beige"]], "ceramic", "glossy", "a flat round plate with a raised rim", "Food is served on it.", ["plain", "checkered"]),
    _spec("book", _DAILY_USE, _book, [["red", "blue", "green", "black", "navy", "purple"], ["white", "cream"]], "paper and cardboard", "matte", "a flat rectangular block", "It is read for study or pleasure.", ["plain", "striped"]),
    _spec("battery", _DAILY_USE, _battery, [["black", "blue", "green", "orange"], ["silver"]], "metal and plastic", "glossy", "a small cylinder", "It powers remote controls, toys and torches.", ["plain", "striped"]),
    _spec("candle", _DAILY_USE, _candle, [["white", "red", "cream", "purple", "pink"], ["black"]], "wax", "matte", "a cylinder with a wick on top", "It is lit to give light or a pleasant smell."),
    _spec("calculator", _DAILY_USE, _calculator, [["black", "gray", "silver", "blue"], ["light blue", "green"], ["white", "gray"]], "plastic", "matte", "a flat rectangle with buttons", "It is used to do arithmetic."),
    _spec("medicine_bottle", _DAILY_USE, _medicine_bottle, [["orange", "white", "brown"], ["white", "red", "blue"]], "plastic", "glossy", "a short cylinder with a screw cap", "It stores pills and tablets.", ["plain", "striped"], display="medicine bottle"),
    _spec("canned_beverage", _DAILY_USE, _canned_beverage, [["red", "silver", "blue", "green", "yellow"]], "aluminium", "glossy", "a cylinder with rounded rims", "It holds a soft drink.", ["plain", "striped", "spotted"], display="drink can"),
    _spec("teapot", _DAILY_USE, _teapot, [["white", "blue", "green", "brown", "red"], ["white", "gray"]], "ceramic", "glossy", "a round pot with a spout and a handle", "It is used to brew and pour tea.", ["plain", "spotted"]),
    _spec("tissue", _DAILY_USE, _tissue, [["white", "blue", "pink", "green", "yellow"], ["white"]], "cardboard", "matte", "a rectangular box with a tissue sticking out", "It holds paper tissues.", ["plain", "striped", "spotted"], display="tissue box"),
    _spec("kettle", _DAILY_USE, _kettle, [["silver", "white", "black", "red"], ["black", "gray"]], "stainless steel", "glossy", "a round pot with a handle and a spout", "It boils water.", ["plain"]),
    _spec("vase", _DAILY_USE, _vase, [["blue", "white", "green", "red", "teal", "beige"]], "ceramic", "glossy", "a tall vessel with a curved neck", "It holds flowers.", ["plain", "striped", "spotted"]),
    _spec("glasses_case", _DAILY_USE, _glasses_case, [["black", "brown", "navy", "red"]], "hard plastic", "matte", "an elongated oval", "It protects a pair of glasses.", ["plain", "striped"], display="glasses case"),
    _spec("power_strip", _DAILY_USE, _power_strip, [["white", "black", "gray"], ["black", "white"]], "plastic", "matte", "a long rectangular bar with sockets", "It provides several electrical sockets.", display="power strip"),
    _spec("tape_measure", _DAILY_USE, _tape_measure, [["yellow", "orange", "black", "red"], ["black", "silver"]], "plastic and metal", "glossy", "a round disc with a tab", "It measures lengths.", display="tape measure"),
    _spec("speaker", _DAILY_USE, _speaker, [["black", "gray", "white", "blue"], ["black", "silver"]], "plastic and fabric", "matte", "a boxy block with a round cone", "It plays music.", ["plain", "checkered"]),
    _spec("hammer", _DAILY_USE, _hammer, [["silver", "black", "gray"], ["brown", "red", "yellow"]], "steel and wood", "matte", "a long handle with a heavy head", "It drives nails into wood."),
    _spec("spanner", _DAILY_USE, _spanner, [["silver", "gray", "black"]], "steel", "glossy", "a flat bar with rings at both ends", "It tightens nuts and bolts."),
    _spec("wallet", _DAILY_USE, _wallet, [["brown", "black", "dark brown", "red"]], "leather", "matte", "a flat rectangle", "It holds cards and money.", ["plain", "striped"]),
    _spec("soap", _DAILY_USE, _soap, [["white", "pink", "green", "yellow", "light blue"]], "soap", "smooth", "a rounded flat bar", "It is used to wash hands.", ["plain", "speckled"]),
    _spec("shampoo", _DAILY_USE, _shampoo, [["blue", "white", "green", "pink", "purple"], ["white", "black"]], "plastic", "glossy", "a tall flat bottle with a cap", "It is used to wash hair.", ["plain", "striped"]),
    _spec("toothpaste", _DAILY_USE, _toothpaste, [["white", "blue", "red"], ["white", "blue"]], "soft plastic", "glossy", "a flattened tube with a cap", "It is squeezed onto a toothbrush.", ["plain", "striped"]),
    _spec("mouse", _DAILY_USE, _mouse, [["black", "white", "gray", "silver"], ["gray", "black"]], "plastic", "matte", "a small rounded dome", "It controls a computer cursor.", display="computer mouse"),
    _spec("fork", _DAILY_USE, _fork, [["silver", "gray"]], "stainless steel", "glossy", "a long handle with four tines", "It is used to eat food."),
    # Entertainment
    _spec("toy_car", _ENTERTAINMENT, _toy_car, [["red", "blue", "yellow", "green", "orange"], ["light blue", "white"], ["black"]], "plastic", "glossy", "a small car with four wheels", "Children play with it.", ["plain", "striped"], display="toy car"),
    _spec("toy_bus", _ENTERTAINMENT, _toy_bus, [["yellow", "red", "blue", "green"], ["light blue", "white"], ["black"]], "plastic", "glossy", "a long box-shaped bus with wheels", "Children push it around.", display="toy bus"),
    _spec("toy_boat", _ENTERTAINMENT, _toy_boat, [["white", "red", "blue", "yellow"], ["red", "blue", "white"]], "plastic", "glossy", "a pointed hull with a cabin", "It floats in the bath.", ["plain", "striped"], display="toy boat"),
    _spec("toy_plane", _ENTERTAINMENT, _toy_plane, [["white", "blue", "red", "yellow", "gray"], ["red", "blue", "gray"]], "plastic", "glossy", "a fuselage with wings and a tail", "Children fly it around the room.", display="toy plane"),
    _spec("rubik_cube", _ENTERTAINMENT, _rubik_cube, [["red", "blue", "green", "yellow", "orange"], ["white", "yellow", "blue"]], "plastic", "glossy", "a cube made of small squares", "It is a puzzle whose faces are twisted to match colours.", ["checkered"], display="Rubik's cube"),
    _spec("dice", _ENTERTAINMENT, _dice, [["white", "red", "black", "green"], ["black", "white"]], "plastic", "glossy", "a small cube", "It is rolled in board games.", ["spotted"], display="die"),
    _spec("ball", _ENTERTAINMENT, _ball, [["red", "blue", "yellow", "green", "orange", "white"], ["white", "black", "yellow"]], "rubber", "glossy", "a perfect sphere", "It is thrown, kicked or bounced in games.", ["plain", "striped", "spotted"]),
    _spec("chess", _ENTERTAINMENT, _chess, [["black", "white", "brown", "cream"]], "wood", "glossy", "a small turned figure with a round head", "It is a pawn moved across a chess board.", display="chess pawn"),
    _spec("drum", _ENTERTAINMENT, _drum, [["red", "blue", "white", "green"], ["silver", "golden", "white"]], "wood and skin", "glossy", "a short cylinder with rims", "It is beaten to make rhythm.", ["plain", "striped"], display="toy drum"),
    _spec("whistle", _ENTERTAINMENT, _whistle, [["silver", "red", "black", "orange", "blue"]], "metal", "glossy", "a small barrel with a mouthpiece", "It makes a loud sound when blown."),
    _spec("timer", _ENTERTAINMENT, _timer, [["cream", "light blue", "white"], ["brown", "black", "golden"]], "glass and wood", "glossy", "an hourglass waisted in the middle", "It measures a few minutes of sand.", display="sand timer"),
    _spec("remote_control", _ENTERTAINMENT, _remote_control, [["black", "gray", "white", "silver"], ["red", "gray", "white"]], "plastic", "matte", "a long flat bar with buttons", "It changes the channel on a television.", display="remote control"),
    _spec("table_tennis_bat", _ENTERTAINMENT, _table_tennis_bat, [["red", "black"], ["tan", "brown"]], "rubber and wood", "matte", "a round paddle with a handle", "It hits the ball in table tennis.", display="table tennis bat"),
    # Others
    _spec("box", _OTHERS, _box, [["brown", "tan", "white", "red", "blue"], ["tan", "white", "black"]], "cardboard", "matte", "a rectangular box", "It stores and carries small things.", ["plain", "striped"]),
    _spec("package", _OTHERS, _package, [["tan", "brown", "beige"], ["white"]], "cardboard", "matte", "a flat parcel with a label", "It is sent by post.", ["plain", "striped"]),
    _spec("dumbbell", _OTHERS, _dumbbell, [["black", "red", "blue", "gray", "purple"], ["silver", "black"]], "iron", "matte", "two weights joined by a bar", "It is lifted for exercise."),
    _spec("flower_pot", _OTHERS, _flower_pot, [["brown", "tan", "white", "green", "blue"], ["dark brown"]], "terracotta", "matte", "a tapered pot with a rim", "Plants are grown in it.", ["plain", "striped"], display="flower pot"),
    _spec("red_wine_glass", _OTHERS, _red_wine_glass, [["light blue", "white", "silver"]], "glass", "glossy", "a round bowl on a thin stem", "Red wine is drunk from it.", display="wine glass"),
    _spec("brush", _OTHERS, _brush, [["brown", "red", "blue", "yellow"], ["black", "white", "tan"]], "wood and bristles", "matte", "a handle with a block of bristles", "It sweeps or scrubs surfaces."),
    _spec("magnet", _OTHERS, _magnet, [["red", "blue"], ["silver"]], "magnetised iron", "glossy", "a horseshoe", "It attracts iron objects."),
    _spec("plant", _OTHERS, _plant, [["brown", "white", "tan", "green"], ["green", "dark green", "lime green"]], "leaves and pot", "matte", "a small pot with leaves", "It decorates a desk or shelf.", display="potted plant"),
    _spec("house", _OTHERS, _house, [["white", "cream", "yellow", "light blue"], ["red", "brown", "dark brown"]], "painted wood", "matte", "a box with a pitched roof", "It is a model house for display.", ["plain", "checkered"], display="model house"),
    _spec("conch", _OTHERS, _conch, [["cream", "pink", "beige", "white"]], "shell", "glossy", "a spiral cone", "It is a seashell collected on the beach.", ["striped", "speckled"]),
    _spec("lotus_root", _OTHERS, _lotus_root, [["beige", "tan", "cream"]], "fibrous root", "matte", "a chain of rounded segments", "It is sliced and cooked in soups.", ["plain", "speckled"], display="lotus root"),
)

SPECS_BY_NAME = {spec.name: spec for spec in CLASS_SPECS}
