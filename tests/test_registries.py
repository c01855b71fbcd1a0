"""Methods, modes and warp filters register themselves: the scene accepts exactly what is registered, and a
new one is one module (here, one class in the test) that the whole pipeline then renders with."""

from __future__ import annotations

import numpy as np
import pytest

import fdrender
from fdrender.io import phantoms
from fdrender.renderer import methods, modes, pipeline, warp
from fdrender.renderer.methods.spatial import SpatialFilter
from fdrender.run.prepare import prepare
from fdrender.scene import METHODS, MODES, WARP_FILTERS
from fdrender.scene.vocabulary import Entry, Vocabulary

VOLUME = phantoms.gaussian_blobs((24, 22, 20), (1.0, 1.0, 1.0), [((0.0, 0.0, 0.0), 3.0, 1.0),
                                                                  ((3.0, -2.0, 2.0), 2.5, 0.5)]).astype(np.float32)
CAMERA = {"azimuth": 35, "elevation": 25, "zoom": 1.5}


def test_the_vocabularies_are_the_registries_in_their_listing_order():
    """What a scene accepts is what can render it; the order is the one docs and bench tables use."""
    assert list(METHODS) == ["fourier", "linear", "catmull-rom", "bspline", "cubic", "d0c3-4ef", "standard"]
    assert list(MODES) == ["composite", "mip", "xray", "iso"]
    assert list(WARP_FILTERS) == ["bspline5", "bspline3", "catmull-rom", "d0c3-4ef", "linear"]
    assert (set(METHODS), set(MODES), set(WARP_FILTERS)) == (set(methods.METHODS), set(modes.MODES), set(warp.FILTERS))
    assert METHODS.entry("standard").ignores == ("render.sampling_distance", "render.warp", "render.warp_oversampling",
                                                 "render.gradients")
    assert all(METHODS.entry(name).summary for name in METHODS)


def test_a_name_registered_twice_is_refused():
    """A second entry under a taken name raises, naming the key and the name: two plugins cannot silently
    shadow each other."""
    vocabulary = Vocabulary("render.test")
    vocabulary.add(Entry("a", "the first"))
    with pytest.raises(ValueError, match="render.test: 'a' is registered twice"):
        vocabulary.add(Entry("a", "the second"))


class MinimumProjection(modes.Mode):
    """The smallest sample along each ray: -mip(-volume), so its answer is known."""

    name, summary, position = "minip", "minimum intensity projection", 99

    def start(self, acc, shape, dtype) -> None:
        acc.value = np.full(shape, np.inf, dtype=dtype)

    def accumulate(self, acc, values, rows, cols, path, gradient, k) -> None:
        np.minimum(acc.value[rows, cols], values, out=acc.value[rows, cols])

    def finish(self, acc) -> np.ndarray:
        from fdrender.renderer import optics

        return optics.fill_from_nearest(acc.value[None], np.isfinite(acc.value))


def test_a_new_mode_is_one_class_that_registers_itself(tmp_path):
    """Registered, the mode is a value render.mode accepts and the pipeline renders with; its frame is
    -mip(-volume) bit for bit (negation is exact in every stage, the warp included), and PNG output maps
    its values as it maps mip's (a mode that is not premultiplied holds raw values)."""
    with pytest.raises(fdrender.SceneError, match="render.mode: unknown value"):
        fdrender.render(VOLUME, mode="minip", camera=CAMERA)
    modes.register(MinimumProjection)
    try:
        frame = fdrender.render(VOLUME, mode="minip", camera=CAMERA)
        minimum, maximum = frame.rgba, fdrender.render(-VOLUME, mode="mip", camera=CAMERA).rgba
        inside = maximum[..., 3] > 0
        assert inside.sum() > 500
        np.testing.assert_array_equal(minimum[..., :3][inside], -maximum[..., :3][inside])
        from fdrender.io import image

        pixels = image.read_image(frame.write(tmp_path / "minip.png", bit_depth=16))[0]
        lo, hi = minimum[..., 0][inside].min(), minimum[..., 0][inside].max()
        np.testing.assert_allclose(pixels[..., 0][inside], (minimum[..., 0][inside] - lo) / (hi - lo), atol=1e-4)
    finally:
        del modes.MODES["minip"]
        MODES.remove("minip")
    assert "minip" not in MODES


def test_a_new_method_is_one_registration():
    """A method registered under a new name renders with the pipeline like the built-ins: here linear's
    filter under another name gives linear's bits."""
    methods.register(SpatialFilter("linear", 99, name="trilinear"))
    try:
        keys = dict(mode="xray", camera=CAMERA, sampling_distance=0.5)
        np.testing.assert_array_equal(fdrender.render(VOLUME, method="trilinear", **keys).rgba,
                                      fdrender.render(VOLUME, method="linear", **keys).rgba)
    finally:
        del methods.METHODS["trilinear"]
        METHODS.remove("trilinear")


def test_a_new_warp_filter_is_one_registration():
    """A nearest-sample warp filter, registered, is a value render.warp accepts; every pixel then holds one of
    the intermediate image's samples, which no interpolating filter does."""

    def nearest(image, rows, cols):
        r, c = np.rint(rows).astype(int), np.rint(cols).astype(int)
        inside = (r >= 0) & (r < image.shape[0]) & (c >= 0) & (c < image.shape[1])
        return np.where(inside, image[np.clip(r, 0, image.shape[0] - 1), np.clip(c, 0, image.shape[1] - 1)], 0)

    warp.register("nearest", "the nearest sample", reach=0, position=99)(nearest)
    try:
        frame = fdrender.render(VOLUME, mode="mip", warp="nearest", camera=CAMERA, sampling_distance=0.5)
        scene = frame.scene
        plan = pipeline.plan_view(prepare(scene, VOLUME), scene, frame.camera)
        samples = np.unique(pipeline.intermediate_image(prepare(scene, VOLUME), scene, plan))
        values = frame.rgba[..., 0][frame.rgba[..., 3] > 0]
        assert values.size > 500 and np.isin(values, samples).all()
        smooth = fdrender.render(VOLUME, mode="mip", camera=CAMERA, sampling_distance=0.5).rgba
        assert not np.isin(smooth[..., 0][smooth[..., 3] > 0], samples).all()
    finally:
        del warp.FILTERS["nearest"]
        WARP_FILTERS.remove("nearest")
