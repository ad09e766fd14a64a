"""A tiny synthetic source: flat-shaded tabletop pictures with one box-shaped object.

It needs no simulator and no weights and makes a sample in about a millisecond, which makes
it the quickest way to try the shard format, a training loop, or the engine itself."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from spfactory.core.components import Source, Stage, Task, chunk_tasks
from spfactory.core.masks import encode_rle, mask_bbox
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.core.sample import Sample


class SyntheticParams(Params):
    samples: int = Field(100, ge=1, description="how many pictures")
    samples_per_task: int = Field(25, ge=1, description="pictures per task (one task = one shard group)")
    val_fraction: float = Field(0.2, ge=0, le=1, description="share of tasks in the val split")


@register("source")
class SyntheticSource(Source):
    """Plans `samples` picture ids in tasks of `samples_per_task`; the last tasks go to val."""

    name = "synthetic"
    Params = SyntheticParams

    def plan(self) -> list[Task]:
        p = self.params
        return chunk_tasks(list(range(p.samples)), p.samples_per_task, p.val_fraction)


class DrawParams(Params):
    size: int = Field(128, ge=16, description="picture width and height in pixels")


@register("stage")
class DrawTabletop(Stage):
    """Draws each picture id: a table (receptacle 1) with an object standing on its top."""

    name = "draw_tabletop"
    Params = DrawParams

    def process(self, batch: list[int], task: Task):
        for picture in batch:
            yield self.draw(picture, task)

    def draw(self, picture: int, task: Task) -> Sample:
        size = self.params.size
        rng = np.random.default_rng([self.recipe.seed, picture])
        category = self.recipe.categories[picture % len(self.recipe.categories)]
        without = np.empty((size, size, 3), np.uint8)
        without[:] = rng.integers(150, 230, 3)  # wall
        top = int(rng.integers(size // 3, 2 * size // 3))  # the table runs to the bottom edge
        left = int(rng.integers(0, size // 2))
        right = int(rng.integers(left + size // 4, size + 1))
        receptacles = np.zeros((size, size), np.uint16)
        receptacles[top:, left:right] = 1
        surface = np.zeros((size, size), np.uint8)
        surface[top : top + 3, left:right] = 255
        without[receptacles == 1] = rng.integers(60, 140, 3)
        width = max(2, int(rng.integers(size // 16, size // 5)))
        height = max(2, int(rng.integers(size // 16, size // 4)))
        x0 = int(rng.integers(left, max(left + 1, right - width)))
        target = np.zeros((size, size), bool)
        target[max(0, top - height) : top, x0 : x0 + width] = True
        with_object = without.copy()
        with_object[target] = rng.integers(0, 255, 3)
        key = f"synthetic{picture:08d}"
        meta = {
            "key": key,
            "width": size,
            "height": size,
            "source": {"kind": "synthetic", "uri": f"synthetic/{picture}"},
            "objects": [
                {
                    "category": category,
                    "bbox": mask_bbox(target),
                    "mask": encode_rle(target),
                    "stage": self.name,
                    "receptacle_id": 1,
                }
            ],
            "receptacles": [{"id": 1, "category": "table", "mask": encode_rle(receptacles == 1)}],
        }
        files = {"jpg": without, "orig.jpg": with_object, "receptacles.png": receptacles, "surface.png": surface}
        return Sample(key, meta, files)
