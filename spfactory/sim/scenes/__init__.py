"""Every scene source of render-sim (procedural rooms and homes, HSSD / Habitat, mesh folders) and the loaders."""
