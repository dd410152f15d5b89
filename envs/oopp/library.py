"""The OOPP object library: a manifest of classes and instances with their simulator files.

``default_library()`` builds (once, cached) the embedded set: the procedural classes of
``procedural.py`` plus the real meshes shipped in ``pybullet_data``. ``Library.load(path)`` reads any
manifest, e.g. one written by ``importer.import_omniobject3d``.

Manifest (``manifest.json``)::

    {"version": 1, "meta": {...}, "instances": [
       {"cls", "group", "instance_id", "urdf", "visual", "collision", "texture", "rgba", "scale",
        "size": [x, y, z] metres, "description", "attributes": {...}, "split", "source"}, ...]}

Paths are relative to the manifest's directory. ``split`` is ``train``, ``intra`` (held-out
instance of a train class) or ``inter`` (instance of a held-out class), see ``splits.py``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from .meshio import atomic_write_text, atomic_save_png, box_inertia, urdf_text, write_compound_obj, write_textured_obj
from .procedural import CLASS_SPECS, COLOURS, GROUPS, PATTERN_WORDS, ClassSpec

SPLITS = ("train", "intra", "inter")
LIBRARY_VERSION = 1


def cache_root() -> Path:
    """``$LAVAMAN_CACHE/oopp`` if set, else ``~/.cache/lavaman_rl/oopp``."""
    base = os.environ.get("LAVAMAN_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "lavaman_rl") / "oopp"


@dataclass
class ObjectInstance:
    """One object: its class, files (absolute paths once loaded) and language."""

    cls: str
    group: str
    instance_id: str
    urdf: str
    visual: str
    collision: str
    texture: str | None
    rgba: list
    scale: float
    size: list
    description: str
    attributes: dict = field(default_factory=dict)
    split: str = "train"
    source: str = "procedural"

    @property
    def noun(self) -> str:
        return self.attributes.get("noun") or self.cls.replace("_", " ")


class Library:
    """A set of ``ObjectInstance`` with split / class queries. ``root`` anchors relative paths."""

    def __init__(self, instances: list[ObjectInstance], root: Path, meta: dict | None = None):
        self.instances = list(instances)
        self.root = Path(root)
        self.meta = dict(meta or {})
        self.by_id = {i.instance_id: i for i in self.instances}
        if len(self.by_id) != len(self.instances):
            raise ValueError("library has duplicate instance ids")

    def __len__(self) -> int:
        return len(self.instances)

    def classes(self, split: str | None = None, group: str | None = None) -> list[str]:
        """Sorted class names having at least one instance in ``split`` (any split if None)."""
        return sorted({i.cls for i in self.select(split=split, group=group)})

    def select(self, split: str | None = None, cls: str | None = None, group: str | None = None) -> list[ObjectInstance]:
        if split is not None and split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        return [i for i in self.instances if (split is None or i.split == split)
                and (cls is None or i.cls == cls) and (group is None or i.group == group)]

    def group_of(self, cls: str) -> str:
        for i in self.instances:
            if i.cls == cls:
                return i.group
        raise KeyError(f"unknown class {cls!r}")

    def path(self, rel: str) -> Path:
        return (self.root / rel) if not os.path.isabs(rel) else Path(rel)

    # ------------------------------------------------------------------ persistence
    def save(self, path: Path) -> None:
        """Write the manifest JSON atomically (paths relative to its directory)."""
        path = Path(path)
        rows = []
        for inst in self.instances:
            d = asdict(inst)
            for k in ("urdf", "visual", "collision", "texture"):
                if d[k] is not None:
                    d[k] = os.path.relpath(self.path(d[k]), path.parent)
            rows.append(d)
        atomic_write_text(path, json.dumps({"version": LIBRARY_VERSION, "meta": self.meta, "instances": rows}, indent=1))

    @classmethod
    def load(cls, path: Path) -> "Library":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"library manifest {path} does not exist")
        data = json.loads(path.read_text())
        if "instances" not in data:
            raise ValueError(f"{path} is not a library manifest (no 'instances' list)")
        insts = [ObjectInstance(**row) for row in data["instances"]]
        for inst in insts:
            if inst.split not in SPLITS:
                raise ValueError(f"{path}: instance {inst.instance_id} has split {inst.split!r}, expected {SPLITS}")
            if inst.group not in GROUPS:
                raise ValueError(f"{path}: instance {inst.instance_id} has group {inst.group!r}, expected {GROUPS}")
        return cls(insts, path.parent, data.get("meta"))

    def absolute_urdf(self, inst: ObjectInstance) -> str:
        return str(self.path(inst.urdf))


# ---------------------------------------------------------------------- procedural instances
def _rng(seed: int, name: str, k: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode()), k])


def _texture(slot_rgbs: list, pattern: str, c2: tuple, rng: np.random.Generator, band: int = 32, width: int = 64):
    """Texture ``[band * n_slots, width, 3]``: one horizontal band per colour slot, band 0 patterned."""
    img = np.zeros((band * len(slot_rgbs), width, 3), np.uint8)
    for k, rgb in enumerate(slot_rgbs):
        img[k * band:(k + 1) * band] = rgb
    b0 = img[:band]
    yy, xx = np.mgrid[0:band, 0:width]
    if pattern == "striped":
        mask = (xx // 6) % 2 == 1
    elif pattern == "checkered":
        mask = ((xx // 16) + (yy // 8)) % 2 == 1
    elif pattern == "spotted":
        mask = np.zeros_like(xx, bool)
        for _ in range(7):
            cx, cy = rng.uniform(4, width - 4), rng.uniform(3, band - 3)
            mask |= (xx - cx) ** 2 / 4 + (yy - cy) ** 2 < 5
    elif pattern == "speckled":
        mask = rng.random((band, width)) < 0.12
    else:
        mask = np.zeros_like(xx, bool)
    b0[mask] = c2
    # slight shading noise so surfaces are not flat colour
    noise = rng.normal(0, 6, img.shape[:2])[..., None]
    return np.clip(img.astype(float) + noise, 0, 255).astype(np.uint8)


def _size_word(s: float) -> str:
    return "small" if s < 0.93 else "large" if s > 1.1 else "medium-sized"


def describe(spec: ClassSpec, attrs: dict) -> str:
    """Several sentences (colour, material, shape, use) as OmniObject3D-style descriptions."""
    pat = PATTERN_WORDS[attrs["pattern"]].format(c2=attrs["colour2"])
    look = f"{attrs['colour']}" + (f" and {attrs['colour2']}" if attrs.get("two_tone") else "")
    s1 = f"This is a {attrs['size']} {look} {spec.noun}" + (f" {pat}." if pat else ".")
    s2 = f"It is made of {spec.material} and has a {spec.finish} surface."
    s3 = f"Its shape is {spec.shape}."
    return " ".join([s1, s2, s3, spec.use])


def _contrast(main: str, rng) -> str:
    options = [c for c in ("white", "black", "dark brown", "yellow", "red", "cream") if c != main]
    return str(rng.choice(options))


def build_procedural_instance(spec: ClassSpec, k: int, seed: int, out_dir: Path) -> ObjectInstance:
    """Generate instance ``k`` of ``spec`` into ``out_dir`` (visual OBJ + texture, hulls, URDF)."""
    g = _rng(seed, spec.name, k)
    s = float(g.uniform(0.82, 1.22))
    parts = spec.build(g, s)
    n_slots = max(slot for _, slot in parts) + 1
    offset = int(g.integers(0, 1000))
    names = []
    for slot in range(n_slots):
        pal = spec.palettes[min(slot, len(spec.palettes) - 1)]
        name = pal[(offset + k * (1 + slot)) % len(pal)] if slot == 0 else pal[int(g.integers(len(pal)))]
        if slot > 0 and name == names[0] and len(pal) > 1:
            name = pal[(pal.index(name) + 1) % len(pal)]
        names.append(name)
    pattern = spec.patterns[(offset + k) % len(spec.patterns)]
    c2 = names[1] if n_slots > 1 and names[1] != names[0] else _contrast(names[0], g)
    img = _texture([COLOURS[n] for n in names], pattern, COLOURS[c2], g)
    band = 32 / img.shape[0]

    verts, faces, uvs, hulls, base = [], [], [], [], 0
    for mesh, slot in parts:
        v = np.asarray(mesh.vertices, float)
        lo, hi = v.min(0), v.max(0)
        span = np.maximum(hi - lo, 1e-6)
        u = 0.03 + 0.94 * (v[:, 0] - lo[0]) / span[0]
        w = 0.03 + 0.94 * (v[:, 1] - lo[1]) / span[1]
        vv = 1.0 - (slot + 1) * band + w * band  # band ``slot`` counted from the image top
        verts.append(v), faces.append(np.asarray(mesh.faces) + base), uvs.append(np.c_[u, vv])
        base += len(v)
    verts = np.concatenate(verts)
    centre = (verts.min(0) + verts.max(0)) / 2
    verts = verts - centre
    for mesh, _ in parts:
        hulls.append(trimesh.convex.convex_hull(np.asarray(mesh.vertices) - centre))
    size = verts.max(0) - verts.min(0)
    iid = f"{spec.name}_{k:03d}"
    d = Path(out_dir) / spec.name / iid
    d.mkdir(parents=True, exist_ok=True)
    atomic_save_png(d / "texture.png", img)
    write_textured_obj(d / "visual.obj", verts, np.concatenate(faces), np.concatenate(uvs), "texture.png")
    write_compound_obj(d / "collision.obj", hulls)
    mass = float(np.clip(300.0 * np.prod(size) * 0.5, 0.02, 0.6))
    atomic_write_text(d / "object.urdf", urdf_text(iid, "visual.obj", "collision.obj", mass, box_inertia(mass, size)))
    attrs = {"noun": spec.noun, "colour": names[0], "colour2": c2, "two_tone": n_slots > 1 and names[1] != names[0]
             and spec.name not in ("apple", "banana", "pear", "tomato", "peach", "carrot", "strawberry", "cherry"),
             "size": _size_word(s), "finish": spec.finish, "material": spec.material, "pattern": pattern,
             "shape": spec.shape, "use": spec.use}
    rel = lambda n: str((d / n).relative_to(out_dir))  # noqa: E731
    return ObjectInstance(spec.name, spec.group, iid, rel("object.urdf"), rel("visual.obj"), rel("collision.obj"),
                          rel("texture.png"), [1.0, 1.0, 1.0, 1.0], float(s), [float(x) for x in size],
                          describe(spec, attrs), attrs, "train", "procedural")


# ---------------------------------------------------------------------- pybullet_data meshes
# (class, group, file, collision file or None, base scale, up axis, noun, colours (untextured), material,
#  finish, shape, use)
PYBULLET_OBJECTS = (
    ("duck", "Entertainment", "duck.obj", "duck_vhacd.obj", 0.05, "y", "rubber duck", ["yellow"], "rubber", "glossy",
     "a duck with a round body and a flat beak", "It floats in the bath as a toy."),
    ("teddy_bear", "Entertainment", "teddy2_VHACD_CHs.obj", "teddy2_VHACD_CHs.obj", 0.1, "z", "teddy bear",
     ["brown", "tan", "pink"], "plush fabric", "soft", "a bear with a round head, arms and legs", "Children cuddle it."),
    ("mug", "Daily-use", "objects/mug.obj", "objects/mug_col.obj", 1.0, "z", "mug", ["white", "red", "blue"],
     "ceramic", "glossy", "a cylinder with a handle on one side", "It holds hot drinks such as coffee."),
    ("lego", "Entertainment", "lego/lego.obj", "lego/lego_vhacd.obj", 0.15, "y", "lego brick", ["red", "blue", "yellow"],
     "plastic", "glossy", "a small block with studs on top", "It snaps together with other bricks to build models."),
    ("jenga", "Entertainment", "jenga/jenga.obj", None, (0.15, 0.05, 0.03), "z", "jenga block", ["tan"], "wood",
     "matte", "a long rectangular block", "It is stacked into a tower in a game."),
    ("domino", "Entertainment", "domino/domino.obj", None, 1.3, "auto", "domino", ["white"], "plastic", "glossy",
     "a flat rectangular tile with dots", "It is lined up and toppled in a game."),
    ("soccer_ball", "Entertainment", "soccerball.obj", None, 0.06, "z", "soccer ball", ["white"], "leather", "glossy",
     "a sphere of black and white panels", "It is kicked in a game of football."),
    ("bunny", "Others", "bunny.obj", None, 0.045, "y", "bunny figurine", ["white", "gray", "pink"], "ceramic",
     "glossy", "a sitting rabbit with long ears", "It is a small ornament for a shelf."),
)


def build_pybullet_instances(out_dir: Path, seed: int, scales=(0.9, 1.15)) -> list[ObjectInstance]:
    """Real meshes of ``pybullet_data`` as their own classes (one instance per scale variant)."""
    import pybullet_data

    from .meshprep import MeshError, build_object_files, load_mesh

    root = Path(pybullet_data.getDataPath())
    out = []
    for (name, group, file, col, base, up, noun, colours, material, finish, shape, use) in PYBULLET_OBJECTS:
        mesh = load_mesh(root / file)
        for k, f in enumerate(scales):
            iid = f"{name}_{k:03d}"
            d = Path(out_dir) / name / iid
            scale = np.asarray(base, float) * f
            colour = colours[(k + seed) % len(colours)]
            rgba = [c / 255.0 for c in COLOURS[colour]] + [1.0]
            try:
                info = build_object_files(mesh, d, iid, scale, up=up, collision_src=root / col if col else None,
                                          rgba=rgba)
            except MeshError:
                continue
            if info["texture"] is not None:
                rgba = [1.0, 1.0, 1.0, 1.0]
            attrs = {"noun": noun, "colour": colour, "colour2": colour, "two_tone": False,
                     "size": "small" if f < 1 else "large", "finish": finish, "material": material, "pattern": "plain",
                     "shape": shape, "use": use}
            spec = ClassSpec(name, group, None, ((colour,),), material, finish, shape, use, display=noun)
            rel = lambda n: str((d / n).relative_to(out_dir))  # noqa: E731
            out.append(ObjectInstance(name, group, iid, rel("object.urdf"), rel("visual.obj"), rel("collision.obj"),
                                      rel(info["texture"]) if info["texture"] else None, rgba,
                                      float(np.max(scale)), info["size"], describe(spec, attrs), attrs, "train",
                                      "pybullet_data"))
    return out


# ---------------------------------------------------------------------- the default library
def default_library(seed: int = 0, instances_per_class: int = 4, cache: Path | None = None,
                    rebuild: bool = False) -> Library:
    """The embedded library (procedural + ``pybullet_data``), built once into the cache.

    The build goes to a temporary directory that is renamed into place, so concurrent workers
    never see a half-built library.
    """
    from .splits import assign_splits

    if instances_per_class < 1:
        raise ValueError(f"instances_per_class must be >= 1, got {instances_per_class}")
    root = Path(cache) if cache is not None else cache_root()
    final = root / f"default-v{LIBRARY_VERSION}-seed{seed}-n{instances_per_class}"
    manifest = final / "manifest.json"
    if manifest.is_file() and not rebuild:
        return Library.load(manifest)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    try:
        insts = [build_procedural_instance(spec, k, seed, tmp) for spec in CLASS_SPECS for k in range(instances_per_class)]
        insts += build_pybullet_instances(tmp, seed)
        lib = Library(insts, tmp, {"seed": seed, "instances_per_class": instances_per_class, "source": "default"})
        assign_splits(lib, seed=seed)
        lib.save(tmp / "manifest.json")
        if final.exists() and rebuild:
            shutil.rmtree(final)
        try:
            os.replace(tmp, final)
        except OSError:  # another process finished first: use its copy
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Library.load(manifest)


def load_library(path: str | Path | None = None, **kwargs) -> Library:
    """A manifest path (file or directory holding ``manifest.json``), or the default library if None."""
    if path is None or str(path) in ("", "default"):
        return default_library(**kwargs)
    p = Path(path)
    return Library.load(p / "manifest.json" if p.is_dir() else p)
