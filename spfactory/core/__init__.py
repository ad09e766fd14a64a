"""The small core everything else depends on: samples, masks, shards, recipes, the engine."""
