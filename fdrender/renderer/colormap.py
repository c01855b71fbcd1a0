"""Colour maps of scalar frames (output.colormap) and the sRGB transfer curve: the only cmap importer.

The maps are the cmap package's (the matplotlib/BIDS viridis family, cividis, turbo, gray), not tables typed
in here. A map's colours are sRGB-encoded, as the maps are published: `lookup` returns them so, and
`srgb_decode` gives the linear light the rest of fdrender composites in (docs/design.md §1).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from fdrender.scene import COLORMAPS

# the cmap catalogue's names of fdrender's maps (cmap resolves bare names too; these pin the one meant)
_CATALOGUE = {"gray": "matlab:gray", "viridis": "bids:viridis", "magma": "bids:magma", "inferno": "bids:inferno",
              "plasma": "bids:plasma", "cividis": "cividis:cividis", "turbo": "google:turbo"}
_LUT_SIZE = 4096  # entries of the table `lookup` interpolates: far below 16-bit PNG's steps


@lru_cache(maxsize=None)
def _table(name: str) -> np.ndarray:
    if name not in COLORMAPS:
        raise ValueError(f"unknown colour map {name!r} (expected one of {', '.join(COLORMAPS)})")
    import cmap  # noqa: PLC0415 - only frames that map values load it

    return np.asarray(cmap.Colormap(_CATALOGUE[name]).lut(_LUT_SIZE), dtype=np.float64)[:, :3]


def lookup(name: str, t: np.ndarray) -> np.ndarray:
    """sRGB-encoded colours (..., 3) of the map `name` at t in [0, 1] (clipped), linear between the entries."""
    t = np.clip(np.nan_to_num(np.asarray(t, dtype=np.float64), nan=0.0), 0.0, 1.0)
    if name == "gray":  # exactly t: a gray map is the identity on code values
        return np.repeat(t[..., None], 3, axis=-1)
    table = _table(name)
    x = t * (len(table) - 1)
    i = np.minimum(x.astype(np.int64), len(table) - 2)
    f = (x - i)[..., None]
    return table[i] * (1 - f) + table[i + 1] * f


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1's curve: linear light in [0, 1] -> sRGB code values in [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_decode(code: np.ndarray) -> np.ndarray:
    """The inverse of srgb_encode: sRGB code values in [0, 1] -> linear light."""
    x = np.clip(code, 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))
