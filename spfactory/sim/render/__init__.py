"""Rendering SceneSpecs in SAPIEN: the world (bodies, physics settling, cameras) and the render device."""
