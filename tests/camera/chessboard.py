"""Chessboard views rendered with known intrinsics and distortion (real OpenCV warps), for calibration tests."""

from __future__ import annotations

import cv2
import numpy as np

PX_PER_M = 4000.0  # texture resolution of the board


def board_texture(pattern: tuple[int, int], square: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The board image and A (3x3): board plane (m, origin at the first inner corner) -> texture px."""
    cols, rows = pattern
    sq = round(square * PX_PER_M)
    m = round(margin * PX_PER_M)
    tex = np.full(((rows + 1) * sq + 2 * m, (cols + 1) * sq + 2 * m), 255, np.uint8)
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                tex[m + j * sq: m + (j + 1) * sq, m + i * sq: m + (i + 1) * sq] = 0
    offset = m + sq
    A = np.array([[PX_PER_M, 0, offset], [0, PX_PER_M, offset], [0, 0, 1.0]])
    return tex, A


def distortion_map(K, dist, size) -> np.ndarray:
    """(H, W, 2): for each distorted pixel, the ideal pixel its ray goes through."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, K, dist, P=K).reshape(h, w, 2)


def render_view(K, size, pattern, square, rvec, tvec, rng, und: np.ndarray) -> np.ndarray:
    w, h = size
    tex, A = board_texture(pattern, square, margin=square)
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float))
    H = K @ np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, dtype=float)])  # board plane -> ideal pixel
    ideal = cv2.warpPerspective(tex, H @ np.linalg.inv(A), (w, h), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=200)
    # Distort: each output (distorted) pixel samples the ideal image where its undistorted ray lands.
    image = cv2.remap(ideal, und[..., 0], und[..., 1], cv2.INTER_LINEAR, borderValue=200)
    image = cv2.GaussianBlur(image, (0, 0), 0.6).astype(np.float32) + rng.normal(0, 2.0, (h, w))
    return cv2.cvtColor(np.clip(image, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def render_views(K, dist, size, pattern, square, n, seed=0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    cols, rows = pattern
    centre = np.array([(cols - 1) * square / 2, (rows - 1) * square / 2, 0.0])
    views = []
    und = distortion_map(K, dist, size)
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        R, _ = cv2.Rodrigues(rvec)
        distance = rng.uniform(0.35, 0.5)
        shift = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), distance])
        tvec = shift - R @ centre  # the board centre at `shift` in the camera frame
        views.append(render_view(K, size, pattern, square, rvec, tvec, rng, und))
    return views
