"""HSSD / Habitat scene datasets as SceneSpecs (the rules all user scenes share: spfactory.sim.scenes.assemble).

HSSD / Habitat (source `habitat_scenes`)
---------------------------------------
A dataset folder as hssd-hab ships it (the fields read are listed; others are ignored)::

    <root>/scenes/<name>.scene_instance.json
        stage_instance: {template_name: "stages/<name>", translation?, rotation?}
        translation_origin?: "asset_local" (HSSD) | "COM"
        object_instances: [{template_name, translation?, rotation?, non_uniform_scale?,
                            uniform_scale?, translation_origin?, motion_type?}]
        articulated_object_instances: NOT loaded (URDF objects: cabinets, fridges); a warning
            says how many were left out, and their space stays empty.
    <root>/stages/<name>.stage_config.json   {render_asset: "<name>.glb", up?, front?}
    <root>/objects/**/<template>.object_config.json   {render_asset, up?, front?, semantic_id?}
    <root>/semantics/objects.csv   columns `id` (= template name) and `main_category`

- Habitat is Y-up (gravity -Y): a Habitat point (x, y, z) is (x, -z, y) here, so a rotation
  about Habitat's Y by an angle is the same yaw about our z.
- `rotation` is a unit quaternion [w, x, y, z]; `translation` in metres; a placed asset is
  world = T(translation) R(rotation) S(non_uniform_scale x uniform_scale) O(up, front) asset,
  where O turns the asset's `up`/`front` (default [0, 1, 0] / [0, 0, -1]) to Habitat's.
  With `translation_origin` "COM" the translation places the asset's bounding-box centre
  (Habitat's centre of mass, approximated) instead of its origin.
- `template_name` resolves to `objects/**/<name>.object_config.json` (its `render_asset`
  next to it), or names a .glb/.gltf/.obj file under the root directly.
- Categories, first match wins: `category_map` (keyed by template name or raw category), the
  metadata CSV's category column for the template (decomposed parts `<id>_part_<n>` use the
  row of `<id>`), the object config's `semantic_id` through `semantics/*semantic_lexicon.json`
  ({"classes": [{"name", "id"}]}). Nothing found: clutter.
- `motion_type` is ignored: every body is static, objects stay where the scene put them.
- Lighting: the scene's `default_lighting` is not read; every scene gets DEFAULT_LIGHTING.
"""

from __future__ import annotations

import csv
import functools
import logging
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spfactory.core.recipe import RecipeError
from spfactory.sim.scenes.assemble import (
    Z_UP_FROM_Y_UP,
    Instance,
    LoadedScene,
    assemble_scene,
    orientation_transform,
    placed_part,
    quaternion_transform,
    read_json,
    scale_transform,
    translation_transform,
)
from spfactory.sim.scenes.categories import normalise_category
from spfactory.sim.scenes.meshfiles import MESH_SUFFIXES, joined_mesh, load_mesh_parts
from spfactory.sim.scenes.sources import SceneLoadError

log = logging.getLogger(__name__)


@functools.lru_cache(maxsize=8)
def _object_configs(root: str) -> dict[str, Path]:
    """template name -> object_config.json path, for every object config under root/objects."""
    base = Path(root) / "objects"
    suffix = ".object_config.json"
    return {p.name[: -len(suffix)]: p for p in sorted((base if base.is_dir() else Path(root)).rglob(f"*{suffix}"))}


@functools.lru_cache(maxsize=8)
def _csv_categories(path: str, id_column: str, category_column: str) -> dict[str, str]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {id_column, category_column} - set(reader.fieldnames or ())
        if missing:
            raise RecipeError(
                f"metadata_csv {path}: no column {', '.join(sorted(missing))}; it has {reader.fieldnames}"
            )
        return {row[id_column]: row[category_column] for row in reader if row[category_column]}


@functools.lru_cache(maxsize=8)
def _lexicon(root: str) -> dict[int, str]:
    """semantic_id -> class name from the dataset's semantic lexicon, if it has one."""
    names = {}
    for path in sorted((Path(root) / "semantics").glob("*semantic_lexicon.json")):
        try:
            names.update({int(c["id"]): c["name"] for c in read_json(path, "semantic lexicon").get("classes", [])})
        except (KeyError, TypeError, ValueError):
            raise SceneLoadError(f'semantic lexicon {path}: expected {{"classes": [{{"name", "id"}}, ...]}}') from None
    return names


_PART_SUFFIX = re.compile(r"_part_\d+$")


@dataclass(frozen=True)
class HabitatDataset:
    """A Habitat scene dataset folder (HSSD layout) and how its categories are read."""

    root: Path
    scene_dir: str = "scenes"
    metadata_csv: Path | None = None  # None: <root>/semantics/objects.csv when it exists
    id_column: str = "id"
    category_column: str = "main_category"
    category_map: dict[str, str] = field(default_factory=dict)

    def scene_names(self) -> list[str]:
        suffix = ".scene_instance.json"
        return sorted(p.name[: -len(suffix)] for p in (self.root / self.scene_dir).glob(f"*{suffix}"))

    def scene_path(self, name: str) -> Path:
        return self.root / self.scene_dir / f"{name}.scene_instance.json"

    def categories(self) -> dict[str, str]:
        """template id -> raw category, from the metadata CSV (empty without one)."""
        path = self.metadata_csv or self.root / "semantics" / "objects.csv"
        if self.metadata_csv is None and not path.is_file():
            return {}
        return _csv_categories(str(path), self.id_column, self.category_column)

    def category(self, template: str, config: dict) -> str:
        """The raw category of an object template (module docstring: first match wins)."""
        overrides = {normalise_category(k): v for k, v in self.category_map.items()}
        stem = Path(template).name.removesuffix(".object_config.json")
        if normalise_category(stem) in overrides:
            return overrides[normalise_category(stem)]
        rows = self.categories()
        raw = rows.get(stem) or rows.get(_PART_SUFFIX.sub("", stem))
        if raw is None and "semantic_id" in config:
            raw = _lexicon(str(self.root)).get(int(config["semantic_id"]))
        raw = raw or ""
        return overrides.get(normalise_category(raw), raw)

    def _asset(self, config_path: Path, what: str) -> tuple[Path, dict]:
        config = read_json(config_path, f"{what} config")
        if "render_asset" not in config:
            raise SceneLoadError(f"{what} config {config_path} has no render_asset")
        return config_path.parent / config["render_asset"], config

    def object_asset(self, template: str) -> tuple[Path, dict]:
        """(mesh path, object config) of an object template."""
        if template.lower().endswith(MESH_SUFFIXES):
            return self.root / template, {}
        if template.endswith(".object_config.json") and (self.root / template).is_file():
            return self._asset(self.root / template, "object")
        name = Path(template).name.removesuffix(".object_config.json")
        config = _object_configs(str(self.root)).get(name)
        if config is None:
            raise SceneLoadError(
                f"object template {template!r} not found: no {name}.object_config.json under "
                f"{self.root / 'objects'}; check the dataset root and that the objects are downloaded"
            )
        return self._asset(config, "object")

    def stage_asset(self, template: str) -> tuple[Path, dict]:
        """(mesh path, stage config) of a stage template such as "stages/102344049"."""
        if template.lower().endswith(MESH_SUFFIXES):
            return self.root / template, {}
        name = template.removesuffix(".stage_config.json")
        for candidate in (
            self.root / f"{name}.stage_config.json",
            self.root / "stages" / f"{Path(name).name}.stage_config.json",
        ):
            if candidate.is_file():
                return self._asset(candidate, "stage")
        raise SceneLoadError(f"stage {template!r} not found: no {name}.stage_config.json under {self.root}")

    def load(self, name: str, *, seed: int = 0, categories: Iterable[str] | None = None) -> LoadedScene:
        """The scene `<root>/<scene_dir>/<name>.scene_instance.json`."""
        path = self.scene_path(name)
        doc = read_json(path, "scene instance")
        stage = doc.get("stage_instance")
        if not stage or not stage.get("template_name"):
            raise SceneLoadError(f"no navigable floor: {path} has no stage_instance (the building shell)")
        stage_path, stage_config = self.stage_asset(stage["template_name"])
        world_from_stage = Z_UP_FROM_Y_UP @ self._instance_transform(stage, stage_config, stage_path, "asset_local")
        structure = [(placed_part(p, world_from_stage), "auto") for p in load_mesh_parts(stage_path)]
        origin = doc.get("translation_origin", "asset_local")
        instances = []
        for index, entry in enumerate(doc.get("object_instances", [])):
            template = entry.get("template_name")
            if not template:
                raise SceneLoadError(f"{path}: object instance {index} has no template_name")
            asset, config = self.object_asset(template)
            try:
                transform = self._instance_transform(entry, config, asset, entry.get("translation_origin", origin))
            except (TypeError, ValueError) as err:  # a translation of 2 numbers, a scale that is a string, ...
                raise SceneLoadError(f"{path}: object instance {index} ({template}): {err}") from None
            instances.append(Instance(template, asset, Z_UP_FROM_Y_UP @ transform, self.category(template, config)))
        articulated = len(doc.get("articulated_object_instances", []))
        if articulated:
            log.warning(
                "scene %s: %d articulated objects (URDF) are not loaded; their space stays empty", name, articulated
            )
        return assemble_scene(name, structure, instances, seed=seed, categories=categories, what=f"scene {name}")

    @staticmethod
    def _instance_transform(entry: dict, config: dict, asset: Path, origin: str) -> np.ndarray:
        """Habitat-frame T R S O (and the COM offset) of a scene instance."""
        scale = np.asarray(entry.get("non_uniform_scale", (1.0, 1.0, 1.0)), dtype=np.float64)
        scale = scale * float(entry.get("uniform_scale", 1.0))
        orient = orientation_transform(config.get("up", (0.0, 1.0, 0.0)), config.get("front", (0.0, 0.0, -1.0)))
        if normalise_category(origin) == "com":  # move the bounding-box centre to the origin
            orient = translation_transform(-joined_mesh(load_mesh_parts(asset), orient).bounds.mean(axis=0)) @ orient
        local = scale_transform(scale) @ orient
        rotation = quaternion_transform(entry.get("rotation", (1.0, 0.0, 0.0, 0.0)))
        return translation_transform(entry.get("translation", (0.0, 0.0, 0.0))) @ rotation @ local
