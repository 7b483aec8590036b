"""Splitting dot regions at the luma saddle between two darkness peaks (identify.split)."""

from __future__ import annotations

import numpy as np
import pytest

from identify import ExtractParams, IdentifyError
from identify.split import split_regions


def _bumps(centres, sigma=1.3, shape=(24, 32)):
    """Darkness of Gaussian dots (peak 100) and one region: where it exceeds 20."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    dark = np.zeros(shape)
    for cy, cx in centres:
        dark = np.maximum(dark, 100.0 * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * sigma**2)))
    labels = (dark > 20.0).astype(np.int32)
    return labels, dark.astype(np.float32)


def test_two_touching_dots_are_split_between_their_peaks():
    labels, dark = _bumps([(12.0, 12.0), (12.3, 17.0)])
    assert np.unique(labels).tolist() == [0, 1]  # one region holds both
    out, n = split_regions(labels, 2, dark, 0.9, 2.0)
    assert n == 3
    a, b = out[12, 12], out[12, 17]
    assert {int(a), int(b)} == {1, 2}
    # every pixel went to the nearer dot; none left the region or joined the background
    assert np.array_equal(out > 0, labels > 0)
    yy, xx = np.nonzero(labels)
    nearer_a = (xx - 12.0) ** 2 + (yy - 12.0) ** 2 < (xx - 17.0) ** 2 + (yy - 12.3) ** 2
    assert np.mean((out[yy, xx] == a) == nearer_a) > 0.97
    # the pieces' darkness-weighted centres lie near the dots (the merged one lay between)
    for label, cx in ((a, 12.0), (b, 17.0)):
        w = dark * (out == label)
        assert abs((w * np.arange(32)).sum() / w.sum() - cx) < 0.6
    w = dark * (labels == 1)
    assert abs((w * np.arange(32)).sum() / w.sum() - 14.5) < 0.3


def test_one_dot_with_a_shallow_ripple_is_not_split():
    labels, dark = _bumps([(12.0, 12.0)], sigma=2.0)
    ripple = dark.copy()
    ripple[12, 15] += 12.0  # a second local maximum, but no dip below 0.9 of it
    out, n = split_regions(labels, 2, ripple, 0.9, 2.0)
    assert n == 2 and out is labels


def test_peaks_closer_than_the_separation_are_one_dot():
    labels, dark = _bumps([(12.0, 12.0), (12.0, 15.0)], sigma=0.8)
    labels = (dark > 5.0).astype(np.int32)
    assert split_regions(labels, 2, dark, 0.9, 2.0)[1] == 3
    out, n = split_regions(labels, 2, dark, 0.9, 3.5)
    assert n == 2 and out is labels


def test_a_flat_region_and_no_region_are_left_as_they_are():
    labels = np.zeros((10, 10), np.int32)
    labels[3:7, 2:8] = 1
    flat = np.where(labels > 0, 50.0, 0.0).astype(np.float32)
    out, n = split_regions(labels, 2, flat, 0.9, 2.0)
    assert n == 2 and out is labels
    empty = np.zeros((10, 10), np.int32)
    out, n = split_regions(empty, 1, np.zeros((10, 10), np.float32), 0.9, 2.0)
    assert n == 1 and out is empty


def test_the_split_settings_are_checked():
    with pytest.raises(IdentifyError, match="split_saddle"):
        ExtractParams(split_saddle=1.5)
    with pytest.raises(IdentifyError, match="split_min_sep_px"):
        ExtractParams(split_min_sep_px=-1.0)
