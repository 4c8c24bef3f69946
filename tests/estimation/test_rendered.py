"""The plane and saddle must-shows again on pairs from the project renderer (dvs_core.world)."""

from __future__ import annotations

from pairs import K_HAT, REGION, displaced, pair

from dvs_core.estimation import DirectEstimator, EstimatorOptions


def test_world_plane_small_motion():
    pr = pair("plane", displaced([1.5, -1.0, -2.0], [1.0, -1.5, 2.0]))
    r = DirectEstimator(pr.ref.image, REGION, K_HAT).initialise(pr.cur.image)
    print(f"world plane: error {pr.error(r):.4f} px")
    assert r.ok and r.planar and pr.error(r) <= 0.02


def test_world_saddle_parallax_beats_planar():
    pr = pair("saddle", displaced([14.0, -10.0, -4.0], [2.0, 3.0, 4.0]))
    opts = {"parallax_degree": 4}
    r = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(**opts)).initialise(
        pr.cur.image
    )
    r_pl = DirectEstimator(pr.ref.image, REGION, K_HAT, options=EstimatorOptions(parallax="off")).initialise(
        pr.cur.image
    )
    print(f"world saddle: error with parallax {pr.error(r):.4f} px, planar {pr.error(r_pl):.4f} px")
    assert r.ok and not r.planar and pr.error(r) <= 0.1
    assert pr.error(r_pl) > 5 * pr.error(r)
