"""Direct registration (Section IV) of two rendered images of the saddle, checked against the truth.

The estimator sees only the two images, the template box and the assumed intrinsics K̂; the world's
ground truth is used afterwards, to say how far the estimated warp (29) is from the true one.

    python examples/02_register_two_images.py
"""

import numpy as np

from dvs_core.camera import Camera
from dvs_core.estimation import DirectEstimator
from dvs_core.geometry import make_pose, so3_exp
from dvs_core.world import Renderer, make_scene, reference_pose
from dvs_core.world.groundtruth import true_correspondences

camera = Camera.centred(640, 480, 500)  # the TRUE camera renders the images
K_hat = camera.with_intrinsics(au=600, av=560)  # the ASSUMED intrinsics: all the estimator gets
world = Renderer(make_scene("saddle"), camera)
T_ref = reference_pose(1.0)
T_cur = T_ref @ make_pose(so3_exp([0.04, -0.03, 0.15]), [0.04, -0.02, -0.12])
ref, cur = world.render(T_ref), world.render(T_cur)

box = (200, 110, 240, 250)  # template x0, y0, w, h in the reference image
est = DirectEstimator(ref.image, box, K_hat)
reg = est.initialise(cur.image)  # SIFT + RANSAC seed, then ESM coarse to fine
print(f"ok={reg.ok} planar={reg.planar} iterations={reg.iterations} RMS={reg.rms:.2f} grey, {reg.ms:.0f} ms")

# ---- ground truth, for checking only ----------------------------------------------------------------
truth, valid = true_correspondences(ref, T_cur, renderer=world)
inside = valid & est.template.mask.ravel() & camera.in_image(np.nan_to_num(truth, nan=-1.0))
pts = camera.pixel_grid()[inside]
err = np.linalg.norm(reg.warp(pts) - truth[inside], axis=1)
print(f"warp error against the truth over {inside.sum()} template pixels: "
      f"median {np.median(err):.4f} px, 99th percentile {np.percentile(err, 99):.4f} px")
