"""The plain scene format: GLB/OBJ meshes listed in a JSON file per scene (the rules all user scenes
share: spfactory.sim.scenes.assemble).

Plain format (source `mesh_scenes`): one JSON file per scene
------------------------------------------------------------
::

    {
      "scene_id": "living-1",               // optional; default: the file name without .json
      "up": "z",                            // "z" or "y": the up axis of the poses AND the meshes
      "structure": [{"mesh": "shell.glb", "label": "auto"}],   // label: auto|floor|wall|ceiling
      "instances": [{"mesh": "meshes/table.obj", "category": "table",
                     "translation": [1.2, 1.6, 0.0], "yaw_deg": 90, "scale": 1.0}],
      "lighting": {"ambient": [0.35, 0.35, 0.35],                          // optional
                   "lights": [{"kind": "point", "vector": [2, 1.5, 2.2], "color": [0.8, 0.8, 0.7]}]}
    }

(`//` comments explain; they are not JSON.) Mesh paths are relative to the JSON file. Every structure and instance entry takes
`translation` ([0, 0, 0]), either `yaw_deg` (about the up axis) or `rotation` ([w, x, y, z]),
and `scale` (a number or [sx, sy, sz]); world = T R S mesh. Structure with label `auto` is
split like a Habitat stage; a label names the whole mesh. Light vectors are in the file's
frame (directions for "directional", positions for "point").
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from spfactory.sim.scene import DEFAULT_LIGHTING, Light, Lighting
from spfactory.sim.scenes.assemble import (
    Z_UP_FROM_Y_UP,
    Instance,
    LoadedScene,
    assemble_scene,
    placed_part,
    quaternion_transform,
    read_json,
    scale_transform,
    translation_transform,
)
from spfactory.sim.scenes.meshfiles import load_mesh_parts
from spfactory.sim.scenes.sources import SceneLoadError
from spfactory.sim.scenes.surfaces import StructureLabel


class _Placement(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mesh: str = Field(description="mesh file (.glb, .gltf, .obj), relative to the scene JSON")
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float | None = Field(None, description="rotation about the up axis, degrees")
    rotation: tuple[float, float, float, float] | None = Field(None, description="quaternion [w, x, y, z]")
    scale: float | tuple[float, float, float] = 1.0

    @model_validator(mode="after")
    def _one_rotation(self):
        if self.yaw_deg is not None and self.rotation is not None:
            raise ValueError("give either yaw_deg or rotation, not both")
        return self


class _StructureEntry(_Placement):
    label: StructureLabel = Field("auto", description="floor, wall, ceiling, or auto (split by normals)")


class _InstanceEntry(_Placement):
    category: str = Field(description="object or receptacle category, or anything else (clutter)")


class _LightEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["directional", "point"]
    vector: tuple[float, float, float]
    color: tuple[float, float, float]


class _LightingEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ambient: tuple[float, float, float]
    lights: list[_LightEntry] = []


class PlainScene(BaseModel):
    """One scene of the plain format (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    scene_id: str | None = Field(None, pattern=r"^[A-Za-z0-9_.-]+$")
    up: Literal["z", "y"] = "z"
    structure: list[_StructureEntry] = Field(min_length=1)
    instances: list[_InstanceEntry] = []
    lighting: _LightingEntry | None = None


def _plain_transform(entry: _Placement, frame: np.ndarray, up_axis: np.ndarray) -> np.ndarray:
    if entry.rotation is not None:
        rotation = quaternion_transform(entry.rotation)
    else:
        rotation = trimesh.transformations.rotation_matrix(np.deg2rad(entry.yaw_deg or 0.0), up_axis)
    return frame @ translation_transform(entry.translation) @ rotation @ scale_transform(entry.scale)


def load_plain_scene(path: str | Path, *, seed: int = 0, categories: Iterable[str] | None = None) -> LoadedScene:
    """A scene from a plain-format JSON file (see the module docstring)."""
    path = Path(path)
    try:
        scene = PlainScene.model_validate(read_json(path, "scene file"))
    except ValidationError as err:
        raise SceneLoadError(f"scene file {path} does not follow the plain format: {err}") from None
    frame, up_axis = (
        (np.eye(4), np.array([0.0, 0.0, 1.0])) if scene.up == "z" else (Z_UP_FROM_Y_UP, np.array([0.0, 1.0, 0.0]))
    )
    structure = []
    for entry in scene.structure:
        transform = _plain_transform(entry, frame, up_axis)
        structure += [(placed_part(p, transform), entry.label) for p in load_mesh_parts(path.parent / entry.mesh)]
    instances = [
        Instance(e.mesh, path.parent / e.mesh, _plain_transform(e, frame, up_axis), e.category) for e in scene.instances
    ]
    lighting = DEFAULT_LIGHTING
    if scene.lighting is not None:
        turn = frame[:3, :3]
        lights = tuple(Light(e.kind, tuple(float(v) for v in turn @ e.vector), e.color) for e in scene.lighting.lights)
        lighting = Lighting(scene.lighting.ambient, lights)
    scene_id = scene.scene_id or path.name.removesuffix(".json")
    return assemble_scene(
        scene_id, structure, instances, seed=seed, categories=categories, lighting=lighting, what=f"scene file {path}"
    )
