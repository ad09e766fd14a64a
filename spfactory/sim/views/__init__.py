"""The render_views stage of render-sim: camera viewpoints, per-view placement labels, the stage itself."""
