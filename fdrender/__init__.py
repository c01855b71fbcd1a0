"""fdrender: volume rendering of sinc quality, by shear-warp with resampling in the frequency domain.

The public Python API (docs/design.md §4)::

    import numpy as np
    import fdrender

    volume = np.load("ct.npy")  # indexed volume[z, y, x]
    frame = fdrender.render(volume, mode="mip", camera={"azimuth": 30, "zoom": 2}, spacing=(0.5, 0.5, 1.0))
    frame.write("ct.png")

Names are loaded when first used, so ``import fdrender`` (and the command line's --help) pays for no numerics.
"""

from __future__ import annotations

import importlib

from fdrender.scene import vocabulary as _vocabulary
from fdrender.version import __version__


def _register_plugins() -> None:
    # The renderer's registries name the methods, modes and warp filters a scene may ask for. They load when
    # a scene is first read (the scene layer imports no renderer).
    for module in ("fdrender.renderer.methods", "fdrender.renderer.modes", "fdrender.renderer.warp"):
        importlib.import_module(module)


_vocabulary.filled_by(_register_plugins)

# name -> the module that defines it
_EXPORTS = {
    "render": "fdrender.run.api", "render_orbit": "fdrender.run.api", "Frame": "fdrender.run.api",
    "load_scene": "fdrender.run.load", "parse_scene": "fdrender.run.load",
    "prepare": "fdrender.run.prepare", "render_frame": "fdrender.renderer.pipeline",
    "Scene": "fdrender.scene", "VolumeSpec": "fdrender.scene", "CameraSpec": "fdrender.scene",
    "RenderSpec": "fdrender.scene", "TransferFunction": "fdrender.scene", "TFPoint": "fdrender.scene",
    "LightingSpec": "fdrender.scene", "LightSpec": "fdrender.scene", "OutputSpec": "fdrender.scene",
    "OrbitSpec": "fdrender.scene",
    "METHODS": "fdrender.scene", "MODES": "fdrender.scene", "WARP_FILTERS": "fdrender.scene",
    "FdrenderError": "fdrender.errors", "SceneError": "fdrender.errors", "VolumeError": "fdrender.errors",
    "ResourceError": "fdrender.errors", "OutputError": "fdrender.errors", "FdrenderWarning": "fdrender.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fdrender' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
