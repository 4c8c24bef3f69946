description: >
  The paper's Fig. 3: a unicycle with an off-axle pan-tilt camera (assumed 8 cm off a 40 cm axle),
  320x240 images, assumed focal 440 px with the principal point at the centre, lambda_v = lambda_w = 0.3,
  no path planning, stop at ||eps_v|| < 0.01; the final RMS grey-level error is reported.
world: {shape: saddle, size: 0.5, curvature: 1.0, distance: 1.0, noise_sigma: 1.0}
camera: {width: 320, height: 240, au: 400, av: 410, u0: 165.0, v0: 116.0}
assumed: {au: 440, av: 440}
initial: {translation_cm: [10.0, 0.0, -25.0], rotation_deg: [0.0, 8.0, 0.0]}
robot: {kind: unicycle, mounting_offset: 0.08, true_mounting_offset: 0.10, axle_length: 0.40}
control: {error: nonmetric, law: proportional, lambda_v: 0.3, lambda_w: 0.3}
stop: {tol_v: 0.01, tol_w: 1.0, max_steps: 3000}
dt: 0.1
