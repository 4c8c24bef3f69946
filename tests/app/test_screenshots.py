"""The README's screenshots: JPEG, under 200 kB each, and the encoder keeps a screenshot under the
bound (the best quality that fits) or says it cannot."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.screenshots import MAX_BYTES, jpeg

IMG = Path(__file__).resolve().parents[2] / "docs" / "img"


@pytest.mark.parametrize("name", ["lesson.jpg", "comparison.jpg", "08-comparison.jpg"])
def test_readme_screenshots_are_jpeg_under_200_kb(name):
    data = (IMG / name).read_bytes()
    assert len(data) < MAX_BYTES == 200_000
    img = Image.open(io.BytesIO(data))
    assert img.format == "JPEG" and img.size[0] >= 1200
    assert np.asarray(img.convert("L")).std() > 20  # a picture, not a blank page


def _png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def test_jpeg_fits_the_bound_or_says_why():
    rng = np.random.default_rng(0)
    smooth = np.repeat(np.linspace(0, 255, 1400, dtype=np.uint8)[None, :, None], 860, axis=0).repeat(3, 2)
    out = jpeg(_png(smooth))
    assert len(out) < MAX_BYTES and Image.open(io.BytesIO(out)).size == (1400, 860)
    noise = rng.integers(0, 256, (860, 1400, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="does not fit in 200000 bytes"):
        jpeg(_png(noise))
