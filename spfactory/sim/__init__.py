"""The simulator: procedural rooms (rooms, meshes) and user scenes (scenes) built, settled and rendered in SAPIEN 3."""
