"""The rasteriser's per-face coefficients give the barycentrics of every pixel's hit (raster.py)."""

import numpy as np

from dvs_core.camera import Camera
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world.raster import barycentrics, rasterise


def test_barycentrics_rebuild_the_ray_hit_of_every_pixel(saddle_renderer, T_ref):
    """b0 v0 + b1 v1 + b2 v2 of the pixel's face is z · K⁻¹ [c, r, 1]ᵀ, the depth the z-buffer kept."""
    cam: Camera = saddle_renderer.camera
    T = T_ref @ make_pose(so3_exp(np.radians([10.0, -6.0, 20.0])), [0.05, -0.03, 0.1])
    R, t = T[:3, :3], T[:3, 3]
    verts = (saddle_renderer._verts - t) @ R
    faces = saddle_renderer._faces
    zbuf, tri, coef = rasterise(verts, faces, cam.K, cam.width, cam.height)
    bary = barycentrics(coef, tri)
    hit = tri >= 0
    assert 0.99 < hit.mean()  # the background fills the view around the saddle
    r, c = np.nonzero(hit)
    b1, b2 = bary[r, c, 0], bary[r, c, 1]
    assert b1.min() >= 0 and b2.min() >= 0 and (b1 + b2).max() <= 1 + 1e-12
    v = verts[faces[tri[r, c]]]  # (N, 3 vertices, 3)
    points = (1 - b1 - b2)[:, None] * v[:, 0] + b1[:, None] * v[:, 1] + b2[:, None] * v[:, 2]
    rays = np.stack([c, r, np.ones_like(c)], axis=1) @ np.linalg.inv(cam.K).T
    np.testing.assert_allclose(points, zbuf[r, c, None] * rays, rtol=0, atol=1e-9)
