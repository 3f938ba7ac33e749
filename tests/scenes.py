"""Shared scene builders for the tests (one place, not copied into each test)."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from sagjax import synth


def decode(scene) -> np.ndarray:
    """The scene's JPEG decoded exactly as a user's photo file would be."""
    return cv2.imdecode(np.frombuffer(scene.jpeg_bytes, np.uint8), cv2.IMREAD_GRAYSCALE).astype(
        np.float32
    )


@functools.cache
def paper_view(row: int, image_scale: float = 0.3):
    """(scene, gray image, record dict) of one paper-table row at reduced size."""
    v = synth.paper_table_views(image_scale=image_scale)[row]
    scene = synth.render(v.spec, seed=row)
    rec = dict(scene.record, image="scene.jpg")
    return scene, decode(scene), rec


def curve_rms_px(curve_px: np.ndarray, truth_px: np.ndarray, n: int = 800) -> float:
    """RMS distance from (up to n evenly chosen) fitted-curve points to the true
    centreline polyline (point-to-segment distance)."""
    truth = np.asarray(truth_px, np.float64)
    curve = np.asarray(curve_px, np.float64)
    curve = curve[np.unique(np.linspace(0, len(curve) - 1, min(n, len(curve))).astype(int))]
    a, ab = truth[:-1], np.diff(truth, axis=0)
    L2 = np.maximum(np.sum(ab**2, axis=1), 1e-12)
    d2 = np.empty(len(curve))
    for i0 in range(0, len(curve), 64):
        p = curve[i0 : i0 + 64, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=2) / L2, 0, 1)
        d2[i0 : i0 + 64] = np.min(np.sum((p - (a + t[..., None] * ab)) ** 2, axis=2), axis=1)
    return float(np.sqrt(np.mean(d2)))
