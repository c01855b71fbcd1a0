"""Comparing two images for golden tests: per-channel errors, the pass rule, the amplified difference image, the JSON report.

The numbers, per channel, of A (the result) against B (the expected image), over the pixels where both
are finite: RMS and maximum absolute difference, PSNR = 20 log10(peak / RMS) with peak the largest finite
|value| of the channel in B (1 where B is zero there; infinite where RMS = 0), and the share of pixels
whose difference exceeds `threshold`. Infinities must match: an iso frame's depth Z is +inf where no ray
hit, in both files, and a pixel infinite or NaN in one file but not the same in the other is a mismatch
(counted, and failing any rule). PNG values are compared as stored, straight alpha in [0, 1].
"""

from __future__ import annotations

import json
import math
import os
import secrets
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from fdrender.config import DEFAULT_THRESHOLD, MAX_TOLERANCE, RMS_TOLERANCE
from fdrender.errors import FdrenderError


class ComparisonError(FdrenderError):
    """Two images cannot be compared (size or channels differ)."""


@dataclass(frozen=True)
class Rule:
    """The pass rule: every channel's RMS <= rms, max abs <= max, share over threshold <= pixels (None: no limit)."""

    rms: float | None = RMS_TOLERANCE
    max: float | None = MAX_TOLERANCE
    pixels: float | None = None
    threshold: float = DEFAULT_THRESHOLD


@dataclass(frozen=True)
class ChannelStats:
    rms: float
    max: float
    psnr: float  # inf where the channel is identical
    over: float  # share of the pixels whose |difference| > threshold (mismatched infinities included)
    mismatched: int  # pixels infinite or NaN in one file and not the same in the other


@dataclass(frozen=True)
class Comparison:
    channels: dict[str, ChannelStats]
    rule: Rule
    failures: list[str] = field(default_factory=list)  # one line per broken limit, empty when it passes

    @property
    def passed(self) -> bool:
        return not self.failures


def compare_images(result: np.ndarray, result_channels: list[str], expected: np.ndarray,
                   expected_channels: list[str], rule: Rule | None = None) -> Comparison:
    """Compare (H, W, C) float images channel by channel (see the module) under `rule` (None: Rule()).

    Raises ComparisonError if the sizes or the channel names differ.
    """
    if list(result_channels) != list(expected_channels):
        raise ComparisonError(f"the channels differ (got {', '.join(result_channels)}; "
                              f"expected {', '.join(expected_channels)})")
    if result.shape != expected.shape:
        raise ComparisonError(f"the sizes differ (got {result.shape[1]}x{result.shape[0]}; "
                              f"expected {expected.shape[1]}x{expected.shape[0]})")
    rule = Rule() if rule is None else rule
    stats, failures = {}, []
    for c, name in enumerate(result_channels):
        a, b = result[..., c].astype(np.float64), expected[..., c].astype(np.float64)
        stats[name] = s = _channel_stats(a, b, rule.threshold)
        if s.mismatched:
            failures.append(f"{name}: {s.mismatched} pixels infinite or NaN in only one file (or of other sign)")
        for what, value, limit in (("RMS", s.rms, rule.rms), ("max", s.max, rule.max),
                                   ("pixels over threshold", s.over, rule.pixels)):
            if limit is not None and not value <= limit:
                failures.append(f"{name}: {what} {value:.3g} > {limit:.3g}")
    return Comparison(channels=stats, rule=rule, failures=failures)


def _channel_stats(a: np.ndarray, b: np.ndarray, threshold: float) -> ChannelStats:
    finite = np.isfinite(a) & np.isfinite(b)
    same_special = (~np.isfinite(a)) & ((a == b) | (np.isnan(a) & np.isnan(b)))
    mismatched = ~finite & ~same_special
    diff = np.abs(np.subtract(a, b, where=finite, out=np.zeros_like(a)))
    rms = float(np.sqrt(np.mean(diff[finite] ** 2))) if finite.any() else 0.0
    worst = float(diff.max(initial=0.0))
    peak = float(np.abs(b[finite]).max(initial=0.0)) or 1.0
    psnr = math.inf if rms == 0 else 20 * math.log10(peak / rms)
    over = float(np.mean((diff > threshold) | mismatched))
    return ChannelStats(rms=rms, max=worst, psnr=psnr, over=over, mismatched=int(mismatched.sum()))


def difference_image(result: np.ndarray, expected: np.ndarray, channels: list[str]) -> tuple[np.ndarray, float]:
    """(the amplified difference as (H, W, 4) straight RGBA, the gain it was amplified by).

    RGB is |result - expected| of R, G, B (of the only channel, for one-channel images), raised to the
    alpha difference where that is larger, times the gain that takes the largest difference to 1;
    A = 1 (opaque). Pixels whose infinities do not match are white. AOVs (Z, N) are left out: their
    numbers are in the comparison.
    """
    names = list(channels)
    a, b = result.astype(np.float64), expected.astype(np.float64)
    finite = np.isfinite(a) & np.isfinite(b)
    same_special = (~np.isfinite(a)) & ((a == b) | (np.isnan(a) & np.isnan(b)))
    diff = np.abs(np.subtract(a, b, where=finite, out=np.zeros_like(a)))
    colour = [names.index(n) for n in ("R", "G", "B") if n in names] or [0]
    rgb = diff[..., colour] if len(colour) == 3 else np.repeat(diff[..., colour[:1]], 3, axis=2)
    if "A" in names:
        rgb = np.maximum(rgb, diff[..., names.index("A")][..., None])
    largest = float(rgb.max(initial=0.0))
    gain = 1.0 / largest if largest > 0 else 1.0
    picture = np.clip(rgb * gain, 0.0, 1.0)
    picture[(~finite & ~same_special).any(axis=2)] = 1.0
    return np.concatenate([picture, np.ones(picture.shape[:2] + (1,))], axis=2).astype(np.float32), gain


def report(comparison: Comparison, result: Path, expected: Path, *, settings_differ: dict | None = None,
           diff_image: Path | None = None, gain: float | None = None) -> dict:
    """The comparison as JSON data (PSNR of identical channels: null)."""
    channels = {name: {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(s).items()}
                for name, s in comparison.channels.items()}
    return {
        "result": str(result),
        "expected": str(expected),
        "passed": comparison.passed,
        "rule": asdict(comparison.rule),
        "failures": comparison.failures,
        "channels": channels,
        "settings_differ": {k: list(v) for k, v in (settings_differ or {}).items()},
        "diff_image": None if diff_image is None else str(diff_image),
        "diff_gain": gain,
    }


def write_report(path: Path, data: dict) -> None:
    """Write the JSON report atomically (a temporary name, then renamed)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")  # unique: two writers do not collide
    try:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise FdrenderError(f"{path}: cannot write the report ({err.strerror or err})") from err


def summary(comparison: Comparison) -> list[str]:
    """One line per channel: RMS, max, PSNR, share over the threshold."""
    lines = []
    for name, s in comparison.channels.items():
        psnr = "inf" if math.isinf(s.psnr) else f"{s.psnr:.1f}"
        lines.append(f"{name:>4}  rms {s.rms:.3g}  max {s.max:.3g}  psnr {psnr} dB  "
                     f"over {comparison.rule.threshold:.3g}: {100 * s.over:.3g}%"
                     + (f"  mismatched inf/nan: {s.mismatched}" if s.mismatched else ""))
    return lines
