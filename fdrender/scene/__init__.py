"""The scene: what to render, as frozen dataclasses (model) read from TOML with every problem's key path (parse)."""

from fdrender.scene.model import (
    BOUNDARIES,
    COLORMAPS,
    INTEGRATIONS,
    MAX_LIGHTS,
    METHODS,
    MODES,
    MOVIE_EXTENSIONS,
    OUTPUT_EXTENSIONS,
    PHANTOMS,
    PNG_BIT_DEPTHS,
    PNG_ENCODINGS,
    PRECISIONS,
    SPACING_MAX_RATIO,
    SPACING_RANGE,
    WARP_FILTERS,
    WINDOWS,
    CameraSpec,
    ClipPlane,
    Keyframe,
    LightingSpec,
    LightSpec,
    OrbitSpec,
    OutputSpec,
    RenderSpec,
    Scene,
    TFPoint,
    TransferFunction,
    VolumeSpec,
)
from fdrender.scene.overrides import split_override
from fdrender.scene.parse import load_scene, parse_scene

__all__ = [
    "BOUNDARIES", "COLORMAPS", "INTEGRATIONS", "MAX_LIGHTS", "METHODS", "MODES", "MOVIE_EXTENSIONS", "OUTPUT_EXTENSIONS", "PHANTOMS", "PNG_BIT_DEPTHS", "PNG_ENCODINGS",
    "PRECISIONS",
    "SPACING_MAX_RATIO", "SPACING_RANGE", "WARP_FILTERS", "WINDOWS", "CameraSpec", "ClipPlane", "Keyframe", "LightSpec", "LightingSpec",
    "OrbitSpec", "OutputSpec", "RenderSpec", "Scene", "TFPoint", "TransferFunction", "VolumeSpec", "load_scene",
    "parse_scene", "split_override",
]
