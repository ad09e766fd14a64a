"""Procedural meshes of receptacles, objects, furniture and clutter at real-world sizes, by family."""
