"""Finding a render device for SAPIEN, and saying what to do when there is none."""

from __future__ import annotations

import functools

from spfactory.core.errors import UserError


class RenderDeviceError(UserError, RuntimeError):
    """SAPIEN found no Vulkan device to render with."""


NO_DEVICE_HELP = (
    "SAPIEN found no Vulkan render device, so it cannot render. "
    "On a machine without a GPU (Debian 12), run `make setup`: it installs Mesa >= 24.3's CPU "
    "renderer (lavapipe) from Debian's bookworm-backports (needs root; or run "
    "scripts/install-render-device.sh as root). On a machine with a GPU, install its Vulkan driver. "
    "Debian 12's own Mesa 22.3 is too old for SAPIEN 3."
)


@functools.cache
def check_render_device() -> None:
    """Raise RenderDeviceError with instructions unless SAPIEN can create its render system."""
    import sapien

    try:
        sapien.render.RenderSystem()
    except RuntimeError as error:
        raise RenderDeviceError(f"{NO_DEVICE_HELP} (SAPIEN said: {error})") from None
