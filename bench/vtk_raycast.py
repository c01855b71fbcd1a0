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


def render_orbit(volume: np.ndarray, spacing: tuple[float, float, float], size: tuple[int, int], zoom: float,
                 sampling_distance: float, points: list[tuple[float, tuple[float, float, float], float]],
                 shading: bool, lighting: dict, azimuths: list[float], elevation: float,
                 png: str | None = None) -> dict:
    """Seconds per frame of each azimuth after one untimed warm-up render, with fdrender's camera.

    volume : (nz, ny, nx) float32, centred on the origin as docs/design.md §1 places it.
    sampling_distance : in voxel units, as fdrender's; VTK's SetSampleDistance takes world units.
    points : the transfer function as (value, colour, opacity per voxel unit); VTK's opacity is per
        ScalarOpacityUnitDistance, set to the voxel unit, so both correct opacity the same way.
    lighting : ambient, diffuse, specular, shininess (VTK's default headlight stands for fdrender's).
    png : where to save the first timed frame.
    """
    vtk = _vtk()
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
    distance = 4 * float(np.linalg.norm(np.multiply(volume.shape[::-1], spacing)))

    def look(azimuth: float) -> None:
        phi, theta = np.radians(azimuth), np.radians(elevation)
        eye = np.array([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)])
        right = np.array([-np.sin(phi), np.cos(phi), 0.0])
        camera.SetFocalPoint(0.0, 0.0, 0.0)
        camera.SetPosition(*(eye * distance))
        camera.SetViewUp(*np.cross(eye, right))
        renderer.ResetCameraClippingRange()

    look(azimuths[0])
    window.Render()  # warm-up: builds the mapper's gradient and classification tables
    seconds = []
    for n, azimuth in enumerate(azimuths):
        look(azimuth)
        started = time.perf_counter()
        window.Render()
        seconds.append(time.perf_counter() - started)
        if n == 0 and png:
            grab = vtk.vtkWindowToImageFilter()
            grab.SetInput(window)
            grab.ReadFrontBufferOff()
            grab.Update()
            writer = vtk.vtkPNGWriter()  # writes VTK's bottom-up rows upright
            writer.SetFileName(png)
            writer.SetInputConnection(grab.GetOutputPort())
            writer.Write()
    threads = mapper.GetNumberOfThreads() if hasattr(mapper, "GetNumberOfThreads") else None
    window.Finalize()
    return {"seconds": seconds, "threads": threads, "version": vtk.vtkVersion.GetVTKVersion()}
