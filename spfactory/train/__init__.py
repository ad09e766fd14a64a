"""Training CLIP-UNet on spfactory shards: `spfactory train RECIPE` or, in Python,

from spfactory.train import load_train_recipe, train
summary = train(load_train_recipe("recipes/train-sim-demo.yaml"))
"""

from spfactory.core.lazy import lazy_attributes

_HOMES = {
    "TrainError": "trainer",
    "TrainRecipe": "recipe",
    "Trainer": "trainer",
    "load_train_recipe": "recipe",
    "train": "trainer",
}
__all__ = list(_HOMES)
__getattr__ = lazy_attributes(__name__, _HOMES)
