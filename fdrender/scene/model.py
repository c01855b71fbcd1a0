"""The scene model: frozen dataclasses of every section and the vocabularies of their keys (no numpy, no files).

Configuration precedence, written down once: command line (``--set``, ``-o``) > scene file >
``FDRENDER_*`` environment > the dataclass defaults below. (No scene key reads the environment yet.)

Everything after fdrender.scene.parse takes these frozen dataclasses; nothing else reads the raw TOML dict.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fdrender.scene import paths
from fdrender.scene.vocabulary import Vocabulary

# Per-axis tuples (shape, spacing, target) are in (x, y, z) order, as docs/design.md §1 promises.

BOUNDARIES = ("zero", "periodic", "mirror")
# Filled by the renderer's registries (fdrender.renderer.methods, .modes, .warp): what can render a scene
METHODS = Vocabulary("render.method")
MODES = Vocabulary("render.mode")
WARP_FILTERS = Vocabulary("render.warp")
PRECISIONS = ("float32", "float64")
WINDOWS = ("none", "hann", "hamming", "tukey")  # spectral windows against ringing: fdrender.renderer.spectrum
PHANTOMS = ("marschner-lobb",)
OUTPUT_EXTENSIONS = (".exr", ".png")
PNG_BIT_DEPTHS = (8, 16)
# how PNG code values stand for the linear values: "srgb" encoded with the sRGB curve and tagged sRGB (what
# viewers show right), "linear" as they are, tagged gAMA 1.0 (fdrender.io.image)
PNG_ENCODINGS = ("srgb", "linear")
# the colour maps of scalar frames (mip, xray) in PNGs and movies, and of transfer_function.colormap: the cmap
# package's (fdrender.renderer.colormap)
COLORMAPS = ("gray", "viridis", "magma", "inferno", "plasma", "cividis", "turbo")
MOVIE_EXTENSIONS = (".mp4", ".webm", ".gif")
# transfer_function.colormap: this many points over its range, opacity rising linearly to COLORMAP_OPACITY
COLORMAP_POINTS = 33
COLORMAP_OPACITY = 0.2
# how composite classifies the ray between samples: "point" the transfer function at each sample,
# "preintegrated" each segment between two samples with the scalar linear along it (fdrender.renderer.optics),
# "auto" whichever sample rays through the scene's data measure the more accurate (fdrender.renderer.integration)
INTEGRATIONS = ("auto", "point", "preintegrated")
# how shading finds each sample's gradient (fdrender.renderer.gradients): "spectral" the derivative theorem on
# all three axes (three more slice streams), "slice" differences in the zoomed slice and the derivative theorem
# along k (one more), "differences" differences in the slice and along the ray (none more), "auto" per frame
GRADIENTS = ("auto", "spectral", "slice", "differences")
MAX_LIGHTS = 8
# Voxel spacing outside this box, or more anisotropic than this, makes the resampling grids absurd
# (1e300 never finishes, 1e-300 divides by zero far from here), so the scene refuses it up front.
SPACING_RANGE = (1e-6, 1e6)
SPACING_MAX_RATIO = 1000.0


@dataclass(frozen=True)
class VolumeSpec:
    path: Path | None = None  # absolute (resolved against the scene file's folder)
    phantom: str | None = None
    shape: tuple[int, int, int] | None = None  # (nx, ny, nz): raw files and phantoms
    dtype: str | None = None  # raw files: numpy dtype name, e.g. "uint8", "int16", "float32"
    byte_order: str = "little"  # raw files: "little" | "big"
    array: str | None = None  # .npz: name of the array (default: the only one)
    # (x, y, z); parse_scene takes it from the file's header (NIfTI, NRRD, DICOM, ...) where the scene
    # gives none, else 1
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # one of BOUNDARIES for every axis, or a tuple (x, y, z) of them (parse_scene keeps a plain string
    # where the three agree, so equal settings have one spelling)
    boundary: str | tuple[str, str, str] = "zero"
    # the background value boundary = "zero" pads with, e.g. -1000 for CT in Hounsfield units;
    # the other boundaries never pad, so they ignore it
    pad_value: float = 0.0
    # a low-pass applied to the spectrum against ringing on aliased data; "tukey" tapers the outer
    # window_alpha of the band, "hann" and "hamming" all of it
    window: str = "none"
    window_alpha: float = 0.5
    index: int | None = None  # 4-D data (time points, channels): which 3-D volume to render
    nan: float | None = None  # what NaN and infinite voxels become; None: they are refused
    # a detached header's data file may lie outside the header's folder (an absolute path, '..', a link out)
    allow_external_data: bool = False
    # a file of a DICOM series that cannot be read is left out with a warning instead of failing the series
    skip_unreadable: bool = False
    # ((x, y, z) min, (x, y, z) max) world box: only the volume inside it is rendered (not part of the
    # spectrum: a crop never recomputes it)
    crop: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


@dataclass(frozen=True)
class Keyframe:
    """The camera at one frame of a path: the keys given; None holds the previous keyframe's (the first: [camera]'s)."""

    frame: int = 0
    azimuth: float | None = None
    elevation: float | None = None
    roll: float | None = None
    zoom: float | None = None
    size: tuple[int, int] | None = None
    target: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class CameraSpec:
    azimuth: float = 30.0
    elevation: float = 20.0
    roll: float = 0.0
    zoom: float = 1.0  # pixels per voxel unit
    size: tuple[int, int] | None = None  # (W, H); None: the whole volume fits from any direction
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world point at the image centre
    keyframes: tuple[Keyframe, ...] = ()  # sorted by frame; a frame's camera: fdrender.scene.paths
    projection: str = "orthographic"  # or "perspective": rays from the eye target + distance e (docs/design.md §1)
    distance: float | None = None  # world units from the eye to target; required for perspective


@dataclass(frozen=True)
class RenderSpec:
    method: str = "fourier"
    mode: str = "composite"
    sampling_distance: float = 0.5  # voxel units along the ray
    # RGBA, straight, linear; None: the default of each output (transparent in EXRs, opaque black in PNGs).
    # composite rays are composited over it; the other modes' PNGs are (their EXRs keep the coverage in A)
    background: tuple[float, float, float, float] | None = None
    precision: str = "float32"
    warp: str = "bspline5"
    shading: bool = False  # composite: Blinn-Phong lighting of every sample ([lighting]); iso is always shaded
    iso_value: float | None = None  # iso: the surface drawn (required there)
    gradients: str = "auto"  # one of GRADIENTS, where shading or gradient weights need them
    # intermediate-image samples per final pixel: the warp's error falls with the feature size in
    # intermediate samples (quintic: 1e-5 on 2-pixel features at 1, 2e-7 at 2), its cost rises squared
    warp_oversampling: float = 1.0
    clip: tuple[ClipPlane, ...] = ()  # half-spaces kept, all of them (their intersection with the box)


@dataclass(frozen=True)
class ClipPlane:
    """Keeps the world half-space (p - point) . normal >= 0."""

    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class TFPoint:
    value: float
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    opacity: float = 0.0  # per voxel unit of path length


@dataclass(frozen=True)
class TransferFunction:
    points: tuple[TFPoint, ...] = ()  # sorted by value, at least one
    # [lo, hi] gradient magnitudes (value per voxel unit): opacity is scaled by a ramp from 0 at lo to 1 at
    # hi, so only surfaces show in noisy data; None: no weighting
    gradient_weight: tuple[float, float] | None = None
    integration: str = "auto"  # one of INTEGRATIONS ("auto": per frame, modes.composite.integration)
    # one of COLORMAPS: the points' colours are the map's at their place in the range (fdrender.renderer.optics)
    colormap: str | None = None


@dataclass(frozen=True)
class LightSpec:
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)  # world, from the scene towards the light
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0


@dataclass(frozen=True)
class LightingSpec:
    """Blinn-Phong; with no lights, one headlight at the eye."""

    ambient: float = 0.2
    diffuse: float = 0.7
    specular: float = 0.3
    shininess: float = 32.0
    lights: tuple[LightSpec, ...] = ()


@dataclass(frozen=True)
class OutputSpec:
    path: Path = Path("out/frame.exr")  # relative to the current directory; may hold {frame}
    bit_depth: int = 8  # PNG only: one of PNG_BIT_DEPTHS
    # mip/xray PNG: value mapped to 0 and 1; None: an orbit's bound from the volume, one frame's own min..max
    range: tuple[float, float] | None = None
    encoding: str = "srgb"  # PNG only: one of PNG_ENCODINGS
    colormap: str = "gray"  # mip/xray PNG and movie: one of COLORMAPS
    colorbar: bool = False  # mip/xray PNG: a legend of the colour map, its range and units beside the frame
    units: str = ""  # the colour bar's unit label (mip: the data's; xray: the data's times voxel units)
    movie: Path | None = None  # an orbit's frames also as one movie (.mp4, .webm, .gif); relative to the cwd
    fps: float = 24.0  # the movie's frames per second
    quality: int = 8  # the movie's quality, 1 (smallest) .. 10 (best)
    loop: bool = True  # .gif: play for ever (true) or once

    def frame_path(self, frame: int) -> Path:
        """The file of orbit frame `frame`: `path` with its ``{frame}`` placeholder filled in."""
        return Path(str(self.path).format(frame=frame))


@dataclass(frozen=True)
class OrbitSpec:
    frames: int = 1
    degrees: float = 360.0  # the turn about `axis` over all frames (frame f: degrees * f / frames)
    axis: str | tuple[float, float, float] = "z"  # "x", "y", "z" or a world vector (unit length)
    elevation: float = 0.0  # the tilt towards the axis over all frames, degrees (through its pole and on)


@dataclass(frozen=True)
class Scene:
    source: Path | None = None  # the scene file, for messages
    volume: VolumeSpec = field(default_factory=VolumeSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    render: RenderSpec = field(default_factory=RenderSpec)
    transfer_function: TransferFunction = field(default_factory=TransferFunction)
    lighting: LightingSpec = field(default_factory=LightingSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    orbit: OrbitSpec = field(default_factory=OrbitSpec)
    # the dotted keys the command line set (--set, -o), so a message about them names it, not the file
    overridden: frozenset[str] = frozenset()

    def frame_camera(self, frame: int) -> CameraSpec:
        """The camera of frame `frame`: the orbit's or the keyframes' (fdrender.scene.paths)."""
        return paths.frame_camera(self.camera, self.orbit, frame)
