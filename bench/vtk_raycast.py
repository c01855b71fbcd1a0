"""VTK's CPU ray caster (vtkFixedPointVolumeRayCastMapper, offscreen) timed on a speed scene: the only vtk importer.

The PyPI `vtk` wheel renders offscreen through EGL and Mesa's software OpenGL (Debian's libegl1,
libegl-mesa0, libgl1-mesa-dri); VTK picks its window class when it is imported, so the variable below
must be set first. The ray casting itself runs on the CPU in VTK's own threads; OpenGL only shows the
image it made.
"""

from __future__ import annotations

import os
import time

import numpy as np

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def available() -> str | None:
    """None if VTK imports and renders offscreen here, else why not (one line)."""
    try:
        window = _window((8, 8))
        window.Render()
        window.Finalize()
    except Exception as err:  # ImportError, or a render window that cannot be created
        return f"{type(err).__name__}: {err}".splitlines()[0]
    return None


def _vtk():
    import vtk  # noqa: PLC0415 - imported on first use, after VTK_DEFAULT_OPENGL_WINDOW is set

    return vtk


def _window(size: tuple[int, int]):
    vtk = _vtk()
    window = vtk.vtkRenderWindow()
    if not window.IsA("vtkEGLRenderWindow") and os.environ["VTK_DEFAULT_OPENGL_WINDOW"] == "vtkEGLRenderWindow":
        raise RuntimeError(f"VTK made a {window.GetClassName()}, not an EGL window "
                           "(libegl1, libegl-mesa0, libgl1-mesa-dri missing?)")
    window.SetOffScreenRendering(1)
    window.SetSize(*size)
    window.SetMultiSamples(0)
    return window


class Orbit:
    """One scene set up in VTK, its frames rendered one azimuth at a time (so that another renderer's frames can
    be timed between them): frame(azimuth) -> seconds, then close() -> threads and version."""

    def __init__(self, volume: np.ndarray, spacing: tuple[float, float, float], size: tuple[int, int], zoom: float,
                 sampling_distance: float, points: list[tuple[float, tuple[float, float, float], float]],
                 shading: bool, lighting: dict, warm_azimuth: float, elevation: float, png: str | None = None):
        """volume : (nz, ny, nx) float32, centred on the origin as docs/design.md §1 places it.
        sampling_distance : in voxel units, as fdrender's; VTK's SetSampleDistance takes world units.
        points : the transfer function as (value, colour, opacity per voxel unit); VTK's opacity is per
            ScalarOpacityUnitDistance, set to the voxel unit, so both correct opacity the same way.
        lighting : ambient, diffuse, specular, shininess (VTK's default headlight stands for fdrender's).
        warm_azimuth : the untimed warm-up render's view.
        png : where to save the first timed frame.
        """
        self._vtk, self._elevation, self._png = _vtk(), elevation, png
        self._setup(volume, spacing, size, zoom, sampling_distance, points, shading, lighting)
        self._look(warm_azimuth)
        self._window.Render()  # warm-up: builds the mapper's gradient and classification tables

    def _setup(self, volume, spacing, size, zoom, sampling_distance, points, shading, lighting) -> None:
        vtk = self._vtk
        from vtk.util import numpy_support  # noqa: PLC0415

        nz, ny, nx = volume.shape
        unit = min(spacing)
        image = vtk.vtkImageData()
        image.SetDimensions(nx, ny, nz)
        image.SetSpacing(*spacing)
        image.SetOrigin(*(-(n - 1) / 2 * s for n, s in zip((nx, ny, nz), spacing, strict=True)))
        scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(volume, dtype=np.float32).ravel(), deep=True)
        image.GetPointData().SetScalars(scalars)

        mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        mapper.SetInputData(image)
        mapper.SetBlendModeToComposite()
        mapper.SetAutoAdjustSampleDistances(0)
        mapper.SetSampleDistance(sampling_distance * unit)
        mapper.SetImageSampleDistance(1.0)
        mapper.SetInteractiveSampleDistance(sampling_distance * unit)
        mapper.SetLockSampleDistanceToInputSpacing(0)

        opacity, color = vtk.vtkPiecewiseFunction(), vtk.vtkColorTransferFunction()
        for value, rgb, alpha in points:
            opacity.AddPoint(value, alpha)
            color.AddRGBPoint(value, *rgb)
        prop = vtk.vtkVolumeProperty()
        prop.SetScalarOpacity(opacity)
        prop.SetColor(color)
        prop.SetScalarOpacityUnitDistance(unit)
        prop.SetInterpolationTypeToLinear()
        if shading:
            prop.ShadeOn()
            prop.SetAmbient(lighting["ambient"])
            prop.SetDiffuse(lighting["diffuse"])
            prop.SetSpecular(lighting["specular"])
            prop.SetSpecularPower(lighting["shininess"])
        else:
            prop.ShadeOff()
        actor = vtk.vtkVolume()
        actor.SetMapper(mapper)
        actor.SetProperty(prop)

        renderer = vtk.vtkRenderer()
        renderer.AddVolume(actor)
        renderer.SetBackground(0.0, 0.0, 0.0)
        window = _window(size)
        window.AddRenderer(renderer)
        camera = renderer.GetActiveCamera()
        camera.ParallelProjectionOn()
        # fdrender: pixel pitch h/zoom world units, so the view is H * h/zoom high; VTK's scale is half of it
        camera.SetParallelScale(size[1] * unit / zoom / 2)
        self._distance = 4 * float(np.linalg.norm(np.multiply(volume.shape[::-1], spacing)))
        self._renderer, self._window, self._camera, self._mapper = renderer, window, camera, mapper

    def _look(self, azimuth: float) -> None:
        phi, theta = np.radians(azimuth), np.radians(self._elevation)
        eye = np.array([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)])
        right = np.array([-np.sin(phi), np.cos(phi), 0.0])
        self._camera.SetFocalPoint(0.0, 0.0, 0.0)
        self._camera.SetPosition(*(eye * self._distance))
        self._camera.SetViewUp(*np.cross(eye, right))
        self._renderer.ResetCameraClippingRange()

    def frame(self, azimuth: float) -> float:
        """Seconds to render the view from `azimuth` (the first such view saved to `png`, untimed)."""
        self._look(azimuth)
        started = time.perf_counter()
        self._window.Render()
        seconds = time.perf_counter() - started
        png, self._png = self._png, None
        if png:
            vtk = self._vtk
            grab = vtk.vtkWindowToImageFilter()
            grab.SetInput(self._window)
            grab.ReadFrontBufferOff()
            grab.Update()
            writer = vtk.vtkPNGWriter()  # writes VTK's bottom-up rows upright
            writer.SetFileName(png)
            writer.SetInputConnection(grab.GetOutputPort())
            writer.Write()
        return seconds

    def close(self) -> dict:
        mapper = self._mapper
        threads = mapper.GetNumberOfThreads() if hasattr(mapper, "GetNumberOfThreads") else None
        self._window.Finalize()
        return {"threads": threads, "version": self._vtk.vtkVersion.GetVTKVersion()}
