"""Evaluating SP methods with the paper's metrics: `spfactory eval RECIPE` or, in Python,

from spfactory.eval import evaluate, load_eval_recipe
report = evaluate(load_eval_recipe("recipes/eval-sim.yaml"))
"""

from spfactory.core.lazy import lazy_attributes

_HOMES = {"EvalError": "methods", "EvalRecipe": "recipe", "evaluate": "report", "load_eval_recipe": "recipe"}
__all__ = list(_HOMES)
__getattr__ = lazy_attributes(__name__, _HOMES)
