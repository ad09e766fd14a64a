"""The loader of user scenes: HSSD / Habitat datasets and the plain format, written by scene_files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from spfactory.core.recipe import RecipeError, validate_recipe
from spfactory.sim.render.world import SimWorld
from spfactory.sim.scene import FLOOR_ID, LABEL_CEILING, LABEL_CLUTTER, LABEL_FLOOR, LABEL_WALL, Rect, SceneSpec
from spfactory.sim.scenes.categories import classify
from spfactory.sim.scenes.habitat import HabitatDataset
from spfactory.sim.scenes.meshfiles import MeshShape, texture_mean
from spfactory.sim.scenes.plain import load_plain_scene
from spfactory.sim.scenes.sources import HabitatScenes, MeshScenes, SceneLoadError, scene_source
from spfactory.sim.views.viewpoints import look_at
from tests.sim.scene_files import (
    COUCH_SCALE,
    COUCH_SIZE,
    SCENE_NAME,
    WALL_HEIGHT,
    texture_pixels,
    truncate_file,
    write_hssd_dataset,
    write_plain_scene,
)

TABLE, SHELF, COUCH = 1, 2, 3  # receptacle ids, in file order
VASE, BOOK, TRASH_CAN, FLOOR_VASE, PLANT = 1, 2, 3, 4, 5  # object ids


@pytest.fixture(scope="module")
def hssd(tmp_path_factory):
    return write_hssd_dataset(tmp_path_factory.mktemp("hssd"))


@pytest.fixture(scope="module")
def loaded(hssd):
    return HabitatDataset(hssd.root).load(hssd.scene)


@pytest.fixture(scope="module")
def spec(loaded) -> SceneSpec:
    return loaded.spec


def approx_rect(rect: Rect, expected: tuple, clearance: float | None) -> None:
    assert (rect.x0, rect.y0, rect.x1, rect.y1, rect.z) == pytest.approx(expected, abs=1e-5)
    if clearance is None:
        assert rect.clearance is None
    else:
        assert rect.clearance == pytest.approx(clearance, abs=1e-5)


def world_bounds(shape, pose) -> np.ndarray:
    vertices = np.vstack([p.mesh.vertices for p in shape.parts()])
    world = vertices @ pose[:3, :3].T + pose[:3, 3]
    return np.stack([world.min(axis=0), world.max(axis=0)])


# ---------------------------------------------------------------------------------------------
# HSSD: poses after Y-up -> Z-up, surfaces, assignment, problems, structure.


def test_rotated_table_top_surface_at_its_height_and_footprint(spec):
    table = spec.receptacle(TABLE)
    assert table.category == "table"
    assert table.yaw_deg == pytest.approx(90.0, abs=1e-4)  # 90 deg about Habitat's y is a yaw about z
    # 1.2 x 0.8 m, turned by 90 deg: 0.8 m along x, 1.2 m along y, centred at (1.2, 1.6)
    assert np.array(table.bounds) == pytest.approx(np.array([[0.8, 1.0, 0.0], [1.6, 2.2, 0.75]]), abs=1e-5)
    assert len(table.surfaces) == 1
    approx_rect(table.surfaces[0], (0.8, 1.0, 1.6, 2.2, 0.75), None)
    assert table.pose[:3, 3] == pytest.approx([1.2, 1.6, 0.0], abs=1e-5)  # local origin: bottom centre
    assert world_bounds(table.shape, table.pose) == pytest.approx(np.array(table.bounds), abs=1e-5)


def test_scaled_and_com_placed_instances(spec):
    couch = spec.receptacle(COUCH)
    assert couch.category == "couch"  # the CSV's "sofa", through RECEPTACLE_ALIASES
    assert abs(couch.yaw_deg) == pytest.approx(180.0, abs=1e-4)
    width = COUCH_SIZE[0] * COUCH_SCALE[0]  # non_uniform_scale stretches the asset's x
    assert np.array(couch.bounds) == pytest.approx(
        np.array([[2.4 - width / 2, 0.01, 0.0], [2.4 + width / 2, 0.91, 0.85]]), abs=1e-5
    )
    # the seat, both arms and the back top; the back is at -y (against the wall y = 0) after the yaw
    assert [round(s.z, 3) for s in couch.surfaces] == [0.45, 0.6, 0.6, 0.85]
    assert couch.surfaces[-1].y0 == pytest.approx(0.01, abs=1e-5)
    # the chair's translation is its bounding-box centre (translation_origin COM)
    chair = next(b for b in spec.structure if "chair" in b.name)
    assert chair.label == LABEL_CLUTTER
    assert world_bounds(chair.shape, chair.pose) == pytest.approx(
        np.array([[0.225, 1.375, 0.0], [0.675, 1.825, 0.9]]), abs=1e-5
    )


def test_shelf_levels_with_clearance(spec):
    shelf = spec.receptacle(SHELF)
    assert shelf.category == "shelf"  # the CSV's "shelves"
    lower, top = shelf.surfaces
    approx_rect(lower, (2.82, 2.64, 3.58, 2.99, 0.45), clearance=1.17 - 0.45)  # up to the top board's underside
    approx_rect(top, (2.8, 2.64, 3.6, 2.99, 1.2), clearance=None)


def test_objects_stand_on_their_receptacles(spec):
    placed = {o.id: (o.category, o.receptacle_id, o.surface_index) for o in spec.objects}
    assert placed == {
        VASE: ("vase", TABLE, 0),
        BOOK: ("book", SHELF, 0),
        TRASH_CAN: ("trash can", FLOOR_ID, 0),  # the CSV's "trashcan"
        PLANT: ("potted plant", SHELF, 1),  # no CSV row: semantic_id 7 -> "potted_plant" in the lexicon
    }
    vase = spec.object(VASE)
    assert vase.position == pytest.approx((1.2, 1.35, 0.75), abs=1e-5)
    assert vase.size == pytest.approx((0.12, 0.12, 0.25), abs=1e-5)
    assert all(o.mass_kg is None for o in spec.objects)  # static: they stay where the scene put them
    assert spec.surface_of(spec.object(BOOK)).z == pytest.approx(0.45, abs=1e-5)


def test_object_on_no_valid_receptacle_is_reported_and_kept_as_clutter(loaded):
    (key, reason), *others = loaded.problems
    assert not others
    assert key == f"{SCENE_NAME}-o{FLOOR_VASE:02d}"
    assert "vase" in reason and "stands on the floor" in reason and "table" in reason
    assert FLOOR_VASE not in {o.id for o in loaded.spec.objects}
    clutter = [b for b in loaded.spec.structure if b.label == LABEL_CLUTTER and "vase" in b.name]
    assert len(clutter) == 1
    assert world_bounds(clutter[0].shape, clutter[0].pose)[:, :2].mean(axis=0) == pytest.approx([0.5, 2.6], abs=1e-5)


def test_structure_split_into_floor_walls_ceiling(spec):
    assert spec.room.x0 == spec.room.y0 == 0.0
    assert (spec.room.x1, spec.room.y1, spec.room.wall_height) == pytest.approx((4.0, 3.0, WALL_HEIGHT), abs=1e-5)
    bodies = {b.label: b for b in spec.structure if b.label != LABEL_CLUTTER}
    assert set(bodies) == {LABEL_FLOOR, LABEL_WALL, LABEL_CEILING}
    top_of = {label: max(p.mesh.bounds[1, 2] for p in b.shape.parts()) for label, b in bodies.items()}
    bottom_of = {label: min(p.mesh.bounds[0, 2] for p in b.shape.parts()) for label, b in bodies.items()}
    assert top_of[LABEL_FLOOR] == pytest.approx(0.0, abs=1e-5)
    assert bottom_of[LABEL_CEILING] == pytest.approx(WALL_HEIGHT, abs=1e-5)
    assert (bottom_of[LABEL_WALL], top_of[LABEL_WALL]) == pytest.approx((0.0, WALL_HEIGHT), abs=1e-5)
    assert len(bodies[LABEL_WALL].shape.parts()) == 4  # the walls geometry split into its 4 pieces


def test_wanted_categories_only(hssd):
    loaded = HabitatDataset(hssd.root).load(hssd.scene, categories=["vase"])
    assert [(o.id, o.category) for o in loaded.spec.objects] == [(1, "vase")]
    assert [key for key, _ in loaded.problems] == [f"{SCENE_NAME}-o02"]  # the floor vase is the 2nd vase


def test_classify_names_datasets_use():
    assert classify("Sofa") == ("receptacle", "couch")
    assert classify("bedside_table") == ("receptacle", "nightstand")
    assert classify("potted_plant") == ("object", "potted plant")
    assert classify("Alarm-Clock") == ("object", "alarm clock")
    assert classify("trashcan") == ("object", "trash can")
    assert classify("chair") == ("clutter", "chair")


# ---------------------------------------------------------------------------------------------
# The plain format.


@pytest.mark.parametrize("up", ["z", "y"])
def test_plain_format_gives_the_same_scene(tmp_path, spec, up):
    plain = load_plain_scene(write_plain_scene(tmp_path, up=up))
    assert plain.spec.scene_id == "plain_scene"
    assert plain.spec.room == spec.room
    for got, want in zip(plain.spec.receptacles, spec.receptacles, strict=True):
        assert (got.id, got.category) == (want.id, want.category)
        assert np.array(got.bounds) == pytest.approx(np.array(want.bounds), abs=1e-5)
        for a, b in zip(got.surfaces, want.surfaces, strict=True):
            approx_rect(a, (b.x0, b.y0, b.x1, b.y1, b.z), b.clearance)
    assert [(o.id, o.receptacle_id, o.surface_index) for o in plain.spec.objects] == [
        (o.id, o.receptacle_id, o.surface_index) for o in spec.objects
    ]
    assert [key for key, _ in plain.problems] == [f"plain_scene-o{FLOOR_VASE:02d}"]
    # the OBJ table's texture (through its MTL) gives the same colour as the GLB's embedded one
    assert np.array(table_colors(plain.spec)) == pytest.approx(np.array(table_colors(spec)), abs=1e-6)


def table_colors(spec: SceneSpec) -> list[tuple[float, float, float]]:
    return sorted(p.color for p in spec.receptacle(TABLE).shape.parts())


def test_mesh_shape_colours_from_material_and_texture(hssd):
    parts = MeshShape(str(hssd.object_glb("table"))).parts()
    top, legs = sorted(parts, key=lambda p: -p.mesh.bounds[1, 1])  # the top is the highest (Habitat y up)
    assert top.color == pytest.approx(tuple(texture_mean_of_pixels(texture_pixels())), abs=1e-6)
    assert legs.color == pytest.approx((0.30, 0.18, 0.10), abs=0.003)  # the base colour factor (8-bit)


def texture_mean_of_pixels(pixels: np.ndarray) -> np.ndarray:
    c = pixels.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).reshape(-1, 3).mean(axis=0)


def test_texture_mean_weights_by_alpha():
    from PIL import Image

    rgba = np.zeros((2, 2, 4), np.uint8)
    rgba[0] = (255, 0, 0, 255)
    rgba[1] = (0, 255, 0, 0)  # transparent green does not count
    assert texture_mean(Image.fromarray(rgba)) == pytest.approx([1.0, 0.0, 0.0])


# ---------------------------------------------------------------------------------------------
# Bad input: each a SceneLoadError naming what is wrong.


def test_truncated_glb(tmp_path):
    files = write_hssd_dataset(tmp_path)
    truncate_file(files.object_glb("table"))
    with pytest.raises(SceneLoadError, match="truncated") as err:
        HabitatDataset(files.root).load(files.scene)
    assert files.object_glb("table").name in str(err.value)


def test_missing_texture(tmp_path):
    with pytest.raises(SceneLoadError, match=r"texture '.*\.png' referenced by .*table\.mtl is missing"):
        load_plain_scene(write_plain_scene(tmp_path, texture=False))


def test_stage_without_floor(tmp_path):
    files = write_hssd_dataset(tmp_path, with_floor=False)
    with pytest.raises(SceneLoadError, match="no navigable floor"):
        HabitatDataset(files.root).load(files.scene)


def test_missing_object_template(tmp_path):
    files = write_hssd_dataset(tmp_path)
    config = next(files.object_glb("book").parent.glob("*.object_config.json"))
    config.unlink()
    with pytest.raises(SceneLoadError, match="object template .* not found"):
        HabitatDataset(files.root).load(files.scene)


# ---------------------------------------------------------------------------------------------
# The sources.


def sim_recipe(tmp_path, source: dict):
    return validate_recipe(
        {
            "name": "loader-test",
            "output": str(tmp_path / "out"),
            "categories": ["vase", "book", "trash can", "potted plant"],
            "source": source,
            "stages": [{"stage": "render_views"}],
        }
    )


def test_habitat_source_splits_and_problems(tmp_path, hssd):
    scenes = hssd.root / "scenes"
    for extra in ("other_a", "other_b"):
        shutil.copy(scenes / f"{SCENE_NAME}.scene_instance.json", scenes / f"{extra}.scene_instance.json")
    try:
        source = scene_source(sim_recipe(tmp_path, {"kind": "habitat_scenes", "root": str(hssd.root), "val_last": 1}))
        assert source.scene_ids() == [("other_a", "train"), ("other_b", "train"), (SCENE_NAME, "val")]
        assert [t.split for t in source.plan()] == ["train", "train", "val"]
        assert [key for key, _ in source.problems("other_a")] == ["other_a-o04"]  # loads the scene when needed
        assert source.scene("other_a").objects[0].category == "vase"
        picked = {"kind": "habitat_scenes", "root": str(hssd.root), "scenes": ["other_*"], "val_scenes": ["*_b"]}
        assert scene_source(sim_recipe(tmp_path, picked)).scene_ids() == [("other_a", "train"), ("other_b", "val")]
        (hssd.root / "scene_splits.yaml").write_text("train: [other_a]\nval: [other_b]\n")
        by_file = {"kind": "habitat_scenes", "root": str(hssd.root), "splits_file": "scene_splits.yaml"}
        assert dict(scene_source(sim_recipe(tmp_path, by_file)).scene_ids())["other_b"] == "val"
    finally:
        for extra in ("other_a", "other_b"):
            (scenes / f"{extra}.scene_instance.json").unlink()


def test_habitat_source_errors(tmp_path, hssd):
    missing = scene_source(sim_recipe(tmp_path, {"kind": "habitat_scenes", "root": str(tmp_path / "nowhere")}))
    with pytest.raises(RecipeError, match="no folder"):
        missing.scene_ids()
    none = scene_source(sim_recipe(tmp_path, {"kind": "habitat_scenes", "root": str(hssd.root), "scenes": ["zzz*"]}))
    with pytest.raises(RecipeError, match="no scene"):
        none.scene_ids()
    with pytest.raises(RecipeError, match="category_map"):
        sim_recipe(tmp_path, {"kind": "habitat_scenes", "root": ".", "category_map": {"stool": "spaceship"}})
    with pytest.raises(RecipeError, match="one way to pick val scenes"):
        sim_recipe(tmp_path, {"kind": "habitat_scenes", "root": ".", "val_last": 1, "val_scenes": ["a"]})


def test_category_map_overrides(tmp_path, hssd):
    source = {"kind": "habitat_scenes", "root": str(hssd.root), "category_map": {"chair": "couch", "vase": "clutter"}}
    spec = scene_source(sim_recipe(tmp_path, source)).scene(SCENE_NAME)
    assert [r.category for r in spec.receptacles] == ["table", "shelf", "couch", "couch"]  # the chair is a couch now
    assert "vase" not in {o.category for o in spec.objects}


def test_mesh_source(tmp_path):
    folder = tmp_path / "scenes"
    write_plain_scene(folder, scene_id="room_a")
    write_plain_scene(folder, scene_id="room_b")
    (folder / "broken.json").write_text("{not json")
    source = scene_source(
        sim_recipe(tmp_path, {"kind": "mesh_scenes", "folder": str(folder), "val_scenes": ["room_b"]})
    )
    assert source.scene_ids() == [("broken", "train"), ("room_a", "train"), ("room_b", "val")]
    assert source.scene("room_b").scene_id == "room_b"
    assert source.problems("room_b") == [("room_b-o04", source.problems("room_b")[0][1])]
    with pytest.raises(SceneLoadError, match="not valid JSON"):
        source.scene("broken")


# ---------------------------------------------------------------------------------------------
# Rendering a loaded scene.


def project(K: np.ndarray, world_from_cam: np.ndarray, point) -> tuple[int, int]:
    cam = world_from_cam[:3, :3].T @ (np.asarray(point, dtype=np.float64) - world_from_cam[:3, 3])
    u, v, w = K @ cam
    return round(v / w), round(u / w)  # row, column


def window(image: np.ndarray, row: int, col: int) -> np.ndarray:
    """The 3 x 3 pixels around (row, col)."""
    return image[row - 1 : row + 2, col - 1 : col + 2]


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    c = rgb.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_render_labels_and_texture_colour(spec):
    camera = look_at((3.6, 1.6, 1.6), (1.2, 1.6, 0.5))
    with SimWorld(spec, 160, 120, 70) as world:
        frame = world.render(camera, outputs=["rgb", "label"])
        K = world.intrinsics()
    top_row, top_col = project(K, camera, (1.2, 1.9, 0.75))  # on the table top, clear of the vase
    floor_row, floor_col = project(K, camera, (2.2, 1.6, 0.0))  # the floor in front of the table, below it
    assert floor_row > top_row
    assert np.all(window(frame["label"], top_row, top_col) == TABLE)
    assert np.all(window(frame["label"], floor_row, floor_col) == LABEL_FLOOR)
    assert np.all(window(frame["label"], *project(K, camera, (1.2, 1.35, 0.85))) == 1000 + VASE)
    # the checker top renders in its mean (purple), not in red or blue: compare chromaticities
    pixel = srgb_to_linear(window(frame["rgb"], top_row, top_col).reshape(-1, 3)).mean(axis=0)
    expected = texture_mean_of_pixels(texture_pixels())
    assert pixel / pixel.sum() == pytest.approx(expected / expected.sum(), abs=0.03)


def test_every_source_parameter_is_described():
    for source in (HabitatScenes, MeshScenes):
        assert all(f.description for f in source.Params.model_fields.values()), source.name
