"""The simulator: procedural rooms (layout, meshes) built, settled and rendered in SAPIEN 3."""
