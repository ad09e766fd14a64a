"""Small user scenes written to disk with trimesh, for the loader tests and the render-stage tests.

One room, written in two formats:
- `write_hssd_dataset(root)`: an HSSD-style Habitat dataset (Y-up GLBs, object configs, a scene
  instance, semantics/objects.csv, a semantic lexicon);
- `write_plain_scene(folder)`: the plain format of `spfactory.sim.scenes.plain` (z-up or y-up), with
  the table as OBJ + MTL + PNG texture.
Broken variants: `write_hssd_dataset(root, with_floor=False)` (a shell with no floor),
`truncate_file(path)` (a damaged GLB), `write_plain_scene(folder, texture=False)` (the table's
texture file missing).

The room, in spfactory's world frame (z up, metres): floor [0, 4] x [0, 3] at z = 0, walls
2.5 m high, a ceiling. `LAYOUT` lists what stands in it, by bottom-centre position and yaw.
Object ids (file order of the object instances): 1 vase on the table, 2 book on the shelf's
lower board, 3 trash can on the floor, 4 vase on the floor (no valid receptacle: reported),
5 potted plant on the shelf's top (its category comes from the lexicon, not the CSV).
Receptacle ids: 1 table, 2 shelf, 3 couch. The chair is clutter.
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

ROOM_WIDTH, ROOM_DEPTH, WALL_HEIGHT = 4.0, 3.0, 2.5
SCENE_NAME = "test_scene"

# Habitat (y up) from spfactory's world (z up): (x, y, z) -> (x, z, -y).
Y_UP_FROM_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])

TABLE_SIZE = (1.2, 0.8, 0.75)  # width, depth, height of the table model (its top is textured)
SHELF_SIZE = (0.8, 0.35, 1.2)
SHELF_BOARD = 0.03  # board thickness
SHELF_LOWER_TOP = 0.45  # top of the lower board; the top board spans 1.17-1.20
COUCH_SIZE = (1.5, 0.9, 0.85)  # before the instance's x scale of 1.2
COUCH_SCALE = (1.2, 1.0, 1.0)

# The texture of the table top: a red / blue checker, so its mean (purple) is no pixel's colour.
TEXTURE_COLORS = ((220, 30, 30), (30, 30, 220))


def texture_pixels() -> np.ndarray:
    """The table top's texture, 8 x 8 sRGB."""
    rows, cols = np.indices((8, 8))
    return np.where(((rows + cols) % 2 == 0)[..., None], TEXTURE_COLORS[0], TEXTURE_COLORS[1]).astype(np.uint8)


@dataclass(frozen=True)
class Placed:
    """One instance of the test scene (world frame: bottom-centre position, yaw about z)."""

    name: str  # model name (one template per model)
    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    com_origin: bool = False  # the HSSD instance gives its bounding-box centre, not its origin


LAYOUT: tuple[Placed, ...] = (
    Placed("table", (1.2, 1.6, 0.0), yaw_deg=90.0),  # rotated: its top spans x 0.8-1.6, y 1.0-2.2
    Placed("shelf", (3.2, 2.815, 0.0)),  # back against the wall y = 3
    Placed("couch", (2.4, 0.46, 0.0), yaw_deg=180.0, scale=COUCH_SCALE),  # back against the wall y = 0
    Placed("vase", (1.2, 1.35, 0.75)),  # on the table
    Placed("book", (3.2, 2.815, SHELF_LOWER_TOP)),  # on the shelf's lower board
    Placed("trash_can", (0.4, 0.4, 0.0)),  # on the floor
    Placed("vase", (0.5, 2.6, 0.0)),  # on the floor: no valid receptacle for a vase
    Placed("plant", (3.4, 2.815, SHELF_SIZE[2])),  # on the shelf's top
    Placed("chair", (0.45, 1.6, 0.0), yaw_deg=90.0, com_origin=True),  # clutter, facing the table
)

# HSSD-style main_category of each model in semantics/objects.csv (the plant has no row: its
# category comes from its object config's semantic_id and the lexicon).
CSV_CATEGORIES = {
    "table": "table",
    "shelf": "shelves",
    "couch": "sofa",
    "vase": "vase",
    "book": "book",
    "trash_can": "trashcan",
    "chair": "chair",
}
PLANT_SEMANTIC_ID, PLANT_LEXICON_NAME = 7, "potted_plant"
PLAIN_CATEGORIES = {**CSV_CATEGORIES, "plant": "potted plant"}


def template_id(name: str) -> str:
    """A 40-hex template name like HSSD's (the sha1 of the model name)."""
    return hashlib.sha1(name.encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# Models, z up, origin at the bottom centre, back at +y.


def _box(x0: float, y0: float, z0: float, x1: float, y1: float, z1: float) -> trimesh.Trimesh:
    return trimesh.creation.box(
        extents=(x1 - x0, y1 - y0, z1 - z0),
        transform=trimesh.transformations.translation_matrix(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)),
    )


def _colored(mesh: trimesh.Trimesh, color: tuple[float, float, float], name: str) -> trimesh.Trimesh:
    factor = [round(c * 255) for c in color] + [255]
    material = trimesh.visual.material.PBRMaterial(
        name=name, baseColorFactor=factor, metallicFactor=0.0, roughnessFactor=0.8
    )
    mesh.visual = trimesh.visual.TextureVisuals(material=material)
    return mesh


def _textured_top(x0: float, y0: float, z0: float, x1: float, y1: float, z1: float) -> trimesh.Trimesh:
    top = _box(x0, y0, z0, x1, y1, z1)
    uv = np.column_stack([(top.vertices[:, 0] - x0) / (x1 - x0), (top.vertices[:, 1] - y0) / (y1 - y0)])
    material = trimesh.visual.material.PBRMaterial(
        name="checker",
        baseColorTexture=Image.fromarray(texture_pixels()),
        baseColorFactor=[255, 255, 255, 255],
        metallicFactor=0.0,
        roughnessFactor=0.8,
    )
    top.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    return top


def model(name: str) -> dict[str, trimesh.Trimesh]:
    """The geometries (name -> coloured mesh) of one model of the test scene."""
    if name == "table":
        w, d, h = TABLE_SIZE
        return {
            "top": _textured_top(-w / 2, -d / 2, h - 0.04, w / 2, d / 2, h),
            "legs": _colored(
                trimesh.util.concatenate([_leg(x, y, h - 0.04) for x, y in _corners(w, d, 0.05)]),
                (0.30, 0.18, 0.10),
                "wood",
            ),
        }
    if name == "shelf":
        w, d, h = SHELF_SIZE
        t = SHELF_BOARD
        pieces = [
            _box(-w / 2, -d / 2, 0, -w / 2 + 0.02, d / 2, h - t),  # left side
            _box(w / 2 - 0.02, -d / 2, 0, w / 2, d / 2, h - t),  # right side
            _box(-w / 2 + 0.02, -d / 2, SHELF_LOWER_TOP - t, w / 2 - 0.02, d / 2, SHELF_LOWER_TOP),  # lower board
            _box(-w / 2, -d / 2, h - t, w / 2, d / 2, h),  # top board
        ]
        return {"boards": _colored(trimesh.util.concatenate(pieces), (0.55, 0.40, 0.25), "oak")}
    if name == "couch":
        w, d, h = COUCH_SIZE
        pieces = [
            _box(-w / 2 + 0.1, -d / 2, 0, w / 2 - 0.1, d / 2 - 0.2, 0.45),  # seat
            _box(-w / 2, d / 2 - 0.2, 0, w / 2, d / 2, h),  # back
            _box(-w / 2, -d / 2, 0, -w / 2 + 0.1, d / 2 - 0.2, 0.6),  # arms
            _box(w / 2 - 0.1, -d / 2, 0, w / 2, d / 2 - 0.2, 0.6),
        ]
        return {"fabric": _colored(trimesh.util.concatenate(pieces), (0.25, 0.35, 0.55), "fabric")}
    if name == "vase":
        profile = [(0.0, 0.0), (0.05, 0.0), (0.06, 0.1), (0.035, 0.2), (0.045, 0.25), (0.0, 0.25)]
        return {"glaze": _colored(trimesh.creation.revolve(profile, sections=24), (0.80, 0.20, 0.15), "glaze")}
    if name == "book":
        return {"cover": _colored(_box(-0.075, -0.11, 0, 0.075, 0.11, 0.03), (0.10, 0.40, 0.70), "cover")}
    if name == "trash_can":
        can = trimesh.creation.cylinder(radius=0.15, height=0.45, sections=24).apply_translation((0, 0, 0.225))
        return {"metal": _colored(can, (0.30, 0.30, 0.32), "metal")}
    if name == "plant":
        pot = trimesh.creation.cylinder(radius=0.07, height=0.12, sections=16).apply_translation((0, 0, 0.06))
        leaves = trimesh.creation.icosphere(subdivisions=1, radius=0.1).apply_translation((0, 0, 0.2))
        return {
            "pot": _colored(pot, (0.70, 0.38, 0.24), "clay"),
            "leaves": _colored(leaves, (0.20, 0.50, 0.18), "leaf"),
        }
    if name == "chair":
        seat_z, back_h = 0.45, 0.45
        pieces = [_leg(x, y, seat_z - 0.04, side=0.04) for x, y in _corners(0.45, 0.45, 0.04)]
        pieces += [
            _box(-0.225, -0.225, seat_z - 0.04, 0.225, 0.225, seat_z),
            _box(-0.225, 0.185, seat_z, 0.225, 0.225, seat_z + back_h),
        ]
        return {"frame": _colored(trimesh.util.concatenate(pieces), (0.45, 0.45, 0.42), "frame")}
    raise ValueError(f"no test model {name!r}")


def _corners(w: float, d: float, leg: float) -> list[tuple[float, float]]:
    """Centres of four legs of side `leg` at the corners of a w x d footprint."""
    return [(sx * (w / 2 - leg / 2), sy * (d / 2 - leg / 2)) for sx in (-1, 1) for sy in (-1, 1)]


def _leg(x: float, y: float, height: float, side: float = 0.05) -> trimesh.Trimesh:
    return _box(x - side / 2, y - side / 2, 0, x + side / 2, y + side / 2, height)


def shell(with_floor: bool = True) -> dict[str, trimesh.Trimesh]:
    """The room's shell (z up): a floor slab under [0, 4] x [0, 3], four walls, a ceiling slab."""
    w, d, h, t = ROOM_WIDTH, ROOM_DEPTH, WALL_HEIGHT, 0.1
    walls = [
        _box(-t, -t, 0, w + t, 0, h),
        _box(-t, d, 0, w + t, d + t, h),
        _box(-t, 0, 0, 0, d, h),
        _box(w, 0, 0, w + t, d, h),
    ]
    parts = {
        "walls": _colored(trimesh.util.concatenate(walls), (0.80, 0.78, 0.72), "plaster"),
        "ceiling": _colored(_box(-t, -t, h, w + t, d + t, h + t), (0.90, 0.90, 0.90), "ceiling"),
    }
    if with_floor:
        parts["floor"] = _colored(_box(0, 0, -t, w, d, 0), (0.45, 0.33, 0.22), "parquet")
    return parts


def _export_glb(geometries: dict[str, trimesh.Trimesh], path: Path, transform: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    moved = {name: mesh.copy().apply_transform(transform) for name, mesh in geometries.items()}
    trimesh.Scene(moved).export(path)
    return path


def _export_obj(geometries: dict[str, trimesh.Trimesh], path: Path, transform: np.ndarray) -> Path:
    """OBJ + <stem>.mtl + the textures, next to each other."""
    path.parent.mkdir(parents=True, exist_ok=True)
    moved = trimesh.Scene({name: mesh.copy().apply_transform(transform) for name, mesh in geometries.items()})
    text, files = trimesh.exchange.obj.export_obj(moved, return_texture=True, mtl_name=f"{path.stem}.mtl")
    path.write_text(text)
    for name, data in files.items():
        (path.parent / name).write_bytes(data)
    return path


def _yaw_quaternion_wxyz(yaw_deg: float, axis: int) -> list[float]:
    """[w, x, y, z] of a rotation by yaw_deg about coordinate axis `axis` (1 = y, 2 = z)."""
    half = np.deg2rad(yaw_deg) / 2
    q = [float(np.cos(half)), 0.0, 0.0, 0.0]
    q[1 + axis] = float(np.sin(half))
    return q


# ---------------------------------------------------------------------------------------------
# The HSSD / Habitat dataset.


@dataclass(frozen=True)
class HssdFiles:
    root: Path
    scene: str  # scene name: root/scenes/<scene>.scene_instance.json

    def object_glb(self, name: str) -> Path:
        """The GLB of a model (e.g. "table") in this dataset."""
        tid = template_id(name)
        return self.root / "objects" / tid[0] / f"{tid}.glb"


def write_hssd_dataset(root: Path, *, with_floor: bool = True) -> HssdFiles:
    """The test room as an HSSD-style dataset under `root` (see the module docstring)."""
    root = Path(root)
    for name in {p.name for p in LAYOUT}:
        tid = template_id(name)
        folder = root / "objects" / tid[0]
        _export_glb(model(name), folder / f"{tid}.glb", Y_UP_FROM_Z_UP)
        config = {"render_asset": f"{tid}.glb", "up": [0, 1, 0], "front": [0, 0, -1]}
        if name == "plant":
            config["semantic_id"] = PLANT_SEMANTIC_ID
        (folder / f"{tid}.object_config.json").write_text(json.dumps(config))
    _export_glb(shell(with_floor), root / "stages" / f"{SCENE_NAME}.glb", Y_UP_FROM_Z_UP)
    stage_config = {"render_asset": f"{SCENE_NAME}.glb", "up": [0, 1, 0], "front": [0, 0, -1], "margin": 0.01}
    (root / "stages" / f"{SCENE_NAME}.stage_config.json").write_text(json.dumps(stage_config))
    instances = [_habitat_instance(p) for p in LAYOUT]
    scene = {
        "stage_instance": {"template_name": f"stages/{SCENE_NAME}"},
        "translation_origin": "asset_local",
        "default_lighting": "",
        "object_instances": instances,
        "articulated_object_instances": [],
    }
    (root / "scenes").mkdir(parents=True, exist_ok=True)
    (root / "scenes" / f"{SCENE_NAME}.scene_instance.json").write_text(json.dumps(scene, indent=1))
    (root / "semantics").mkdir(parents=True, exist_ok=True)
    with (root / "semantics" / "objects.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["id", "name", "main_category", "super_category"])
        for name, category in CSV_CATEGORIES.items():
            writer.writerow([template_id(name), f"test {name}", category, "furniture"])
    lexicon = {"classes": [{"name": "chair", "id": 1}, {"name": PLANT_LEXICON_NAME, "id": PLANT_SEMANTIC_ID}]}
    (root / "semantics" / "hssd-hab_semantic_lexicon.json").write_text(json.dumps(lexicon))
    return HssdFiles(root, SCENE_NAME)


def _habitat_instance(p: Placed) -> dict:
    position = np.asarray(p.position, dtype=np.float64)
    if p.com_origin:  # the bounding-box centre of the placed model, not its origin
        centre = trimesh.util.concatenate(list(model(p.name).values())).bounds.mean(axis=0)
        c, s = np.cos(np.deg2rad(p.yaw_deg)), np.sin(np.deg2rad(p.yaw_deg))
        position = position + np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1], centre[2]])
    entry = {
        "template_name": template_id(p.name),
        "translation": (Y_UP_FROM_Z_UP[:3, :3] @ position).tolist(),
        "rotation": _yaw_quaternion_wxyz(p.yaw_deg, axis=1),  # a yaw is a rotation about Habitat's y
        "motion_type": "static",
    }
    if p.scale != (1.0, 1.0, 1.0):
        entry["non_uniform_scale"] = list(p.scale)  # asset x is world x for these models
    if p.com_origin:
        entry["translation_origin"] = "COM"
    return entry


def truncate_file(path: Path, keep: float = 0.5) -> None:
    """Cut a file to `keep` of its bytes (a damaged download)."""
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: int(len(data) * keep)])


# ---------------------------------------------------------------------------------------------
# The plain format.


def write_plain_scene(folder: Path, *, up: str = "z", texture: bool = True, scene_id: str = "plain_scene") -> Path:
    """The test room in the plain format (one JSON + meshes/); returns the JSON's path.

    The table is an OBJ with its MTL and PNG texture (texture=False: the PNG is missing);
    the other models are GLBs. The couch is rotated by a quaternion, the rest by yaw_deg."""
    folder = Path(folder)
    frame = np.eye(4) if up == "z" else Y_UP_FROM_Z_UP
    axis = 2 if up == "z" else 1
    meshes = folder / "meshes"
    for name in {p.name for p in LAYOUT}:
        if name == "table":
            _export_obj(model(name), meshes / "table" / "table.obj", frame)
        else:
            _export_glb(model(name), meshes / f"{name}.glb", frame)
    if not texture:
        for png in (meshes / "table").glob("*.png"):
            png.unlink()
    _export_glb(shell(), meshes / "shell.glb", frame)
    instances = []
    for p in LAYOUT:
        mesh = "meshes/table/table.obj" if p.name == "table" else f"meshes/{p.name}.glb"
        entry = {
            "mesh": mesh,
            "category": PLAIN_CATEGORIES[p.name],
            "translation": (frame[:3, :3] @ p.position).tolist(),
        }
        if p.name == "couch":
            entry["rotation"] = _yaw_quaternion_wxyz(p.yaw_deg, axis)
        else:
            entry["yaw_deg"] = p.yaw_deg
        if p.scale != (1.0, 1.0, 1.0):
            entry["scale"] = list(p.scale)
        instances.append(entry)
    scene = {
        "scene_id": scene_id,
        "up": up,
        "structure": [{"mesh": "meshes/shell.glb", "label": "auto"}],
        "instances": instances,
    }
    path = folder / f"{scene_id}.json"
    path.write_text(json.dumps(scene, indent=1))
    return path
