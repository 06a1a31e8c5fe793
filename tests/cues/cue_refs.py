"""Slow, obvious float64 reference implementations for the cue tests (Python loops)."""

from __future__ import annotations

import math

import pytest
import torch


def pix(img, x: int, y: int) -> float:
    """Pixel (column x, row y) of a [H, W] tensor, 0 outside the image."""
    h, w = img.shape
    if 0 <= x < w and 0 <= y < h:
        return float(img[y, x])
    return 0.0


def bilinear(img, u: float, v: float) -> float:
    """Manual bilinear interpolation, pixel centres at integers, zeros outside."""
    x0, y0 = math.floor(u), math.floor(v)
    fx, fy = u - x0, v - y0
    return (
        (1 - fx) * (1 - fy) * pix(img, x0, y0)
        + fx * (1 - fy) * pix(img, x0 + 1, y0)
        + (1 - fx) * fy * pix(img, x0, y0 + 1)
        + fx * fy * pix(img, x0 + 1, y0 + 1)
    )


def nearest(img, u: float, v: float) -> float:
    """Nearest pixel (round half to even, like grid_sample), zeros outside."""
    return pix(img, round(u), round(v))


def read(img, u: float, v: float, mode: str) -> float:
    return bilinear(img, u, v) if mode == "bilinear" else nearest(img, u, v)


def combine(per_cam_terms, per_cam_valid, per_camera: bool, empty: float) -> float:
    """Mean of per-point terms over valid points: per camera summed, or pooled."""
    if per_camera:
        total = 0.0
        for terms, valid in zip(per_cam_terms, per_cam_valid):
            sel = [t for t, ok in zip(terms, valid) if ok]
            total += sum(sel) / len(sel) if sel else empty
        return total
    sel = [t for terms, valid in zip(per_cam_terms, per_cam_valid) for t, ok in zip(terms, valid) if ok]
    return sum(sel) / len(sel) if sel else empty


@pytest.fixture(autouse=True)
def single_thread():
    """The cue and filter tests use small tensors; run them single-threaded (import this fixture
    into a test module to activate it). On the shared 2-core machine every op above torch's
    parallel grain (32k elements) otherwise waits a scheduler slice for the second thread while
    other processes hold the cores (measured: one anneal_beta call 1 ms -> 600 ms at load 7)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
