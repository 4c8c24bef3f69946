description: >
  The paper's Fig. 2: a textured hyperbolic paraboloid (50 cm, unknown to the method) at 1 m, true
  focal length 500 px, assumed 900/800 px, initial displacement 66.2 cm / 33.7 deg, path planning with
  T = 100 waypoints and lambda = gamma = 10.
world: {shape: saddle, size: 0.5, curvature: 1.0, distance: 1.0, noise_sigma: 0.5}
camera: {width: 640, height: 480, au: 500, av: 500}
assumed: {au: 900, av: 800}
initial: {translation_cm: [-20.95, 21.77, -58.94], rotation_deg: [12.00, -9.60, 30.00]}
robot: {kind: free}
control: {error: nonmetric, law: planned, lam: 10, gamma: 10, waypoints: 100}
stop: {tol_v: 5.0e-5, tol_w: 1.0e-4, max_steps: 600}
dt: 0.01
