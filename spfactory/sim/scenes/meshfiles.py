"""Mesh files of user scenes (GLB/glTF/OBJ): checked for missing pieces, read into coloured Parts."""

from __future__ import annotations

import functools
import json
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import trimesh

from spfactory.sim.scene import Part
from spfactory.sim.scenes.sources import SceneLoadError

MESH_SUFFIXES = (".glb", ".gltf", ".obj")


_DEFAULT_COLOR = (0.6, 0.6, 0.6)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def texture_mean(image) -> np.ndarray:
    """Mean linear RGB of a PIL image (sRGB-encoded, alpha-weighted)."""
    image = image.convert("RGBA")
    if max(image.size) > 256:  # subsample, not average: averaging sRGB values would bias the mean
        image = image.resize((256, 256), resample=0)
    pixels = np.asarray(image, dtype=np.float64) / 255.0
    weight = pixels[..., 3:]
    return (_srgb_to_linear(pixels[..., :3]) * weight).sum(axis=(0, 1)) / max(float(weight.sum()), 1e-9)


def _appearance(visual) -> tuple[tuple[float, float, float], float, float]:
    """(linear colour, roughness, metallic) of a trimesh visual."""
    color, roughness, metallic = np.array(_DEFAULT_COLOR), 0.8, 0.0
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.defined:
        color = _srgb_to_linear(np.asarray(visual.face_colors, dtype=np.float64)[:, :3].mean(axis=0) / 255.0)
    material = getattr(visual, "material", None)
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        factor = material.baseColorFactor
        color = np.ones(3) if factor is None else np.asarray(factor, dtype=np.float64)[:3] / 255.0
        if material.baseColorTexture is not None:
            color = color * texture_mean(material.baseColorTexture)
        roughness = 0.8 if material.roughnessFactor is None else float(material.roughnessFactor)
        metallic = 0.0 if material.metallicFactor is None else float(material.metallicFactor)
    elif isinstance(material, trimesh.visual.material.SimpleMaterial):
        color = np.asarray(material.diffuse, dtype=np.float64)[:3] / 255.0
        if material.image is not None:
            color = color * texture_mean(material.image)
    return tuple(float(c) for c in np.clip(color, 0.0, 1.0)), roughness, metallic


def _missing(path: Path, names: Iterable[str], what: str) -> None:
    for name in names:
        if not (path.parent / name).is_file():
            raise SceneLoadError(
                f"{what} {name!r} referenced by {path} is missing (looked in {path.parent}): "
                "put it next to the mesh file, or re-export the mesh with its textures embedded"
            )


def _external_files(items: list[dict]) -> list[str]:
    return [unquote(i["uri"]) for i in items if "uri" in i and not i["uri"].startswith("data:")]


def _check_gltf_json(path: Path, doc: dict) -> None:
    _missing(path, _external_files(doc.get("buffers", [])), "buffer file")
    _missing(path, _external_files(doc.get("images", [])), "texture")


def _check_references(path: Path) -> None:
    """Raise SceneLoadError for a truncated GLB, or a texture / material library it needs that is
    missing (trimesh would load such a mesh without its texture, silently)."""
    suffix = path.suffix.lower()
    if suffix == ".glb":
        with path.open("rb") as f:
            header = f.read(20)
            if len(header) < 20 or header[:4] != b"glTF":
                raise SceneLoadError(f"{path} is not a GLB file (no glTF header): re-export it as binary glTF")
            _, length, chunk_length, chunk_type = struct.unpack("<IIII", header[4:])
            size = path.stat().st_size
            if size < length:
                raise SceneLoadError(f"{path} is truncated ({size} of {length} bytes): copy or download it again")
            if chunk_type == 0x4E4F534A:  # "JSON"
                try:
                    _check_gltf_json(path, json.loads(f.read(chunk_length)))
                except (ValueError, UnicodeDecodeError) as err:
                    raise SceneLoadError(f"{path} is damaged (its glTF JSON does not parse: {err})") from None
    elif suffix == ".gltf":
        try:
            _check_gltf_json(path, json.loads(path.read_text()))
        except (ValueError, UnicodeDecodeError) as err:
            raise SceneLoadError(f"{path} is damaged (its glTF JSON does not parse: {err})") from None
    elif suffix == ".obj":
        text = path.read_text(errors="replace")
        libraries = [line.split(None, 1)[1].strip() for line in text.splitlines() if line.startswith("mtllib ")]
        _missing(path, libraries, "material library")
        for library in libraries:
            lines = (path.parent / library).read_text(errors="replace").splitlines()
            _missing(
                path.parent / library, [line.split()[-1] for line in lines if line.startswith("map_Kd")], "texture"
            )


@functools.lru_cache(maxsize=256)
def _read_parts(path: str, stamp: tuple[int, int]) -> tuple[Part, ...]:
    """The parts of a mesh file in its own frame; `stamp` (mtime, size) renews the cache entry."""
    file = Path(path)
    _check_references(file)
    try:
        scene = trimesh.load_scene(file)
    except Exception as err:  # trimesh raises many types on damaged files
        raise SceneLoadError(f"cannot read mesh file {file}: {err}; the file is damaged, re-export it") from None
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geometry = scene.geometry[name]
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        color, roughness, metallic = _appearance(geometry.visual)
        mesh = trimesh.Trimesh(geometry.vertices, geometry.faces, process=False).apply_transform(transform)
        parts.append(Part(mesh, color, roughness=roughness, metallic=metallic))
    if not parts:
        raise SceneLoadError(f"mesh file {file} holds no triangles: re-export it with its geometry")
    return tuple(parts)


def load_mesh_parts(path: str | Path) -> tuple[Part, ...]:
    """One Part per geometry of a GLB/glTF/OBJ file, in the file's frame (cached; do not modify)."""
    file = Path(path)
    if file.suffix.lower() not in MESH_SUFFIXES:
        raise SceneLoadError(f"{file}: not a mesh file spfactory reads ({', '.join(MESH_SUFFIXES)})")
    try:
        stat = file.stat()
    except OSError:
        raise SceneLoadError(f"mesh file {file} does not exist: check the path (or the dataset root)") from None
    return _read_parts(str(file.resolve()), (stat.st_mtime_ns, stat.st_size))


@dataclass(frozen=True, eq=False)
class MeshShape:
    """A Shape read from a mesh file (on first use, cached per file), placed by `transform`
    (shape-local from file frame; it may scale)."""

    path: str
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))

    def parts(self) -> list[Part]:
        return [
            Part(p.mesh.copy().apply_transform(self.transform), p.color, p.collide, p.roughness, p.metallic)
            for p in load_mesh_parts(self.path)
        ]


def joined_mesh(parts: Sequence[Part], transform: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate([p.mesh for p in parts]).apply_transform(transform)
    mesh.merge_vertices()
    return mesh
