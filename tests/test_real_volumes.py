"""The real scans Debian packages ship (`make data`), their readers and the example scenes made of them.

Skipped, saying how to get them, where data/ does not hold them; CI (.ci/run) installs the packages.
"""

from pathlib import Path

import numpy as np
import pytest

from fdrender.io import volume
from fdrender.renderer import pipeline
from fdrender.run.load import load_scene
from fdrender.run.prepare import prepare
from fdrender.scene import VolumeSpec

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
PACKAGES = {"Cranium.inv3": "invesalius-examples", "ch2.nii.gz": "mricron-data", "brainsmall.den": "libvolpack1-dev"}


def data_file(name: str) -> Path:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} missing: run `make data` (apt-get install {PACKAGES[name]}; as root make data does it)")
    return path


def test_invesalius_ct_head():
    """The InVesalius CT head reads with its header's shape, int16 dtype and spacing; its values lie in the project's
    recorded scalar range (which a wrong byte order would leave) and the air at its sides is about -1000 HU."""
    spec = VolumeSpec(path=data_file("Cranium.inv3"))
    header = volume.read_header(spec)
    assert header.shape == (108, 256, 256) and header.dtype == np.dtype("<i2")
    np.testing.assert_allclose(header.spacing, (0.9570312, 0.9570312, 1.5))
    ct = volume.load_volume(spec)
    # main.plist's scalar_range is [-1024, 3033]: little-endian int16 lands inside it (big-endian would not)
    assert ct.min() == -1024 and 2900 < ct.max() <= 3033
    assert abs(np.median(ct[:, :, :20]) + 1000) < 30  # air at the sides, in HU


def test_colin27_mri_is_upright_in_ras():
    """The Colin27 MRI reads as 181 x 217 x 181 at 1 mm, and the anatomy shows RAS+: the head narrows towards the top
    z slices, and the face reaches further forward along y than the back of the head does backward."""
    spec = VolumeSpec(path=data_file("ch2.nii.gz"))
    header = volume.read_header(spec)
    assert header.shape == (181, 217, 181) and header.spacing == (1.0, 1.0, 1.0)
    mri = volume.load_volume(spec)
    head = mri > 40
    area = head.sum(axis=(1, 2))  # per z slice
    # z is superior: the head narrows towards the crown, the top slices are nearly empty
    assert area[-5:].mean() < 0.2 * area[90] and area[140] < area[90]
    # y is anterior: at eye level the face (nose) reaches further forward than the back of the head reaches back
    rows = np.nonzero(head[60].any(axis=1))[0]
    centre = head[60].shape[0] / 2
    assert rows.max() - centre > centre - rows.min()


def test_volpack_brainsmall():
    """VolPack's brainsmall.den reads as 84 x 128 x 128 with no spacing, max 202; neighbours along x correlate above
    0.9 (a wrong row length would shear them), and mirroring z, the left-right axis, keeps it most alike."""
    spec = VolumeSpec(path=data_file("brainsmall.den"))
    header = volume.read_header(spec)
    assert header.shape == (84, 128, 128) and header.spacing is None
    brain = volume.load_volume(spec)
    assert brain.max() == 202 and brain[0, :4, :4].max() < 10  # faint noise in the corner
    centred = brain - brain.mean()

    def corr(b):
        return float((centred * (b - b.mean())).sum() / np.sqrt((centred ** 2).sum() * ((b - b.mean()) ** 2).sum()))

    # read x fastest, neighbours along x are alike (a wrong row length would shear the rows apart)
    assert corr(np.roll(brain, 1, axis=2)) > 0.9
    # its slices are sagittal: z is the head's left-right axis, so z mirrored looks most like the head
    assert corr(brain[::-1]) > 0.8 > 0.65 > max(corr(brain[:, ::-1]), corr(brain[:, :, ::-1]))


@pytest.mark.heavy
@pytest.mark.parametrize("name, data", [("ct_head_bone", "Cranium.inv3"), ("ct_head_skin", "Cranium.inv3"),
                                        ("ct_head_bone_open", "Cranium.inv3"), ("mri_head", "ch2.nii.gz")])
def test_example_scenes_render(name, data):
    """Each example scene on a real scan renders a head that fills 10-70 % of the picture, upright (narrower near the
    crown than at the middle), on an opaque background, with the spacing taken from the file's header."""
    data_file(data)
    scene = load_scene(ROOT / "scenes" / f"{name}.toml")
    assert scene.volume.spacing != (1.0, 1.0, 1.0) or data == "ch2.nii.gz"  # from the header
    frame = pipeline.render_frame(prepare(scene), scene, scene.camera)
    alpha = frame.rgba[..., 3]
    height = alpha.shape[0]
    foreground = frame.rgba[..., :3].sum(axis=2) > 0.5  # the head, not the dark background
    rows = np.nonzero(foreground.any(axis=1))[0]
    # a head fills a good part of the picture and stands upright: the crown is a rounded top, so the
    # head is wider below its middle than near the top
    assert 0.1 < foreground.mean() < 0.7 and rows.min() > 0.05 * height
    width_at = foreground.sum(axis=1)
    top, middle = rows.min() + (rows.max() - rows.min()) // 10, (rows.min() + rows.max()) // 2
    assert width_at[top] < 0.8 * width_at[middle]
    assert np.all(alpha == 1)  # opaque background
