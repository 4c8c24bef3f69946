"""Display images drawn as in the paper's figures: template outline, planned path (green) and actual
path (blue) of the control point p* (Fig. 2 (a)-(c): the path (24) planned for ε_v and the one
followed), and the photometric error image of the registration (32).  cv2 only, RGB uint8 out; the
browser view (app.viewer), the REST images and the run videos (:mod:`dvs_core.sim.video`) draw them.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

U8 = NDArray[np.uint8]

GREEN = (0, 200, 0)
BLUE = (40, 90, 255)
YELLOW = (255, 210, 0)
RED = (230, 30, 30)
# error image: grey level = 128 + ERROR_GAIN · (current − reference), saturated
ERROR_GAIN = 2.0


def to_rgb8(image: np.ndarray) -> U8:
    """A float 0..255 grey (H, W) or RGB (H, W, 3) image as RGB uint8 (NaN → 0)."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {a.shape}")
    u8 = np.clip(np.nan_to_num(a, nan=0.0), 0, 255, out=np.empty_like(a)).astype(np.uint8)
    return np.asarray(cv2.cvtColor(u8, cv2.COLOR_GRAY2RGB), dtype=np.uint8) if u8.ndim == 2 else u8


def error_rgb(error: np.ndarray) -> U8:
    """A signed grey-level error image (NaN outside the template) on mid-grey: 0 error = 128."""
    e = np.asarray(error, dtype=np.float32)
    if e.ndim == 3:
        e = e.mean(axis=2)
    valid = np.isfinite(e)
    g = np.where(valid, 128.0 + ERROR_GAIN * np.nan_to_num(e), 0.0)
    return to_rgb8(g)


def error_panel(crop: np.ndarray, box: tuple[int, int, int, int], shape: tuple[int, ...]) -> U8:
    """The registration's error image (32), ``crop`` over the template's ``box``, as a full
    ``shape`` image (:func:`error_rgb`; black outside the template's box)."""
    inside = error_rgb(crop)
    full = np.zeros((*shape[:2], 3), dtype=np.uint8)
    x0, y0 = box[:2]
    full[y0 : y0 + inside.shape[0], x0 : x0 + inside.shape[1]] = inside
    return full


def _polyline(img: U8, points: np.ndarray, color: tuple[int, int, int], scale: float) -> None:
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        return
    ipts = np.round(pts * scale * 16).astype(np.int32)  # 4 fractional bits (cv2 shift)
    if len(ipts) > 1:
        cv2.polylines(img, [ipts.reshape(-1, 1, 2)], False, color, 2, cv2.LINE_AA, shift=4)
    cv2.circle(img, tuple(int(c) for c in ipts[-1]), 5 * 16, color, 2, cv2.LINE_AA, shift=4)


def annotate(
    image: U8,
    *,
    box: tuple[int, int, int, int] | None = None,
    plan: np.ndarray | None = None,
    planned: np.ndarray | None = None,
    actual: np.ndarray | None = None,
    p_star: tuple[float, float] | None = None,
    scale: float = 1.0,
) -> U8:
    """A copy of ``image`` with the template box (yellow), the whole planned path ``plan`` (thin
    green), the planned control point so far (green) and the actual path (blue), and the desired
    position p* (red cross).  Pixel inputs are full resolution; ``scale`` maps them to ``image``
    (e.g. 0.5 for a half-size display image)."""
    out = np.ascontiguousarray(image.copy())
    if box is not None:
        x0, y0, w, h = (int(round(v * scale)) for v in box)
        cv2.rectangle(out, (x0, y0), (x0 + w, y0 + h), YELLOW, 2, cv2.LINE_AA)
    if plan is not None and np.all(np.isfinite(plan)):
        ipts = np.round(np.asarray(plan, dtype=float).reshape(-1, 2) * scale * 16).astype(np.int32)
        cv2.polylines(out, [ipts.reshape(-1, 1, 2)], False, GREEN, 1, cv2.LINE_AA, shift=4)
    if planned is not None:
        _polyline(out, planned, GREEN, scale)
    if actual is not None:
        _polyline(out, actual, BLUE, scale)
    if p_star is not None and np.all(np.isfinite(p_star)):
        c = tuple(int(round(v * scale)) for v in p_star)
        cv2.drawMarker(out, c, RED, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    return out


def shrink(image: U8, max_width: int) -> tuple[U8, float]:
    """Downscale to at most ``max_width`` pixels wide (area filter); returns (image, scale)."""
    h, w = image.shape[:2]
    if w <= max_width:
        return image, 1.0
    s = max_width / w
    small = cv2.resize(image, (max_width, max(1, round(h * s))), interpolation=cv2.INTER_AREA)
    return np.asarray(small, dtype=np.uint8), s


def png(image: U8) -> bytes:
    """PNG bytes of an RGB uint8 image."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def whole_planned_path(
    tel: dict[str, np.ndarray], p_star: tuple[float, float] | None, law: str
) -> np.ndarray | None:
    """The whole planned path of p* (24) in pixels, known from step 0: the straight segment from the
    control point's first image K̂(m*' + ε_v(0)) (= G₀p* + ρ*e₀, whatever K̂) to p* (the image of a
    straight path of m*' + ε*_v(t) is a straight segment).  None without planning or before step 0."""
    first = tel["cp_planned"][np.all(np.isfinite(tel["cp_planned"]), axis=1)][:1]
    if law != "planned" or p_star is None or not len(first):
        return None
    return np.vstack([first, np.asarray(p_star, dtype=float)[None]])
