description: >
  The saddle under Lambertian light that dims and gains a local spot while servoing; the estimator's
  smooth gain surface and bias (30) absorb the change.
world:
  shape: saddle
  noise_sigma: 0.5
  lighting: {ambient: 0.6, diffuse: 0.5, position: [0.3, -0.5, -1.0]}
  lighting_changes:
    - at_step: 20
      ramp_steps: 80
      to: {ambient: 0.45, diffuse: 0.4, position: [-0.4, -0.3, -1.0], gain: 0.8, bias: 20,
           spot: {position: [0.05, -0.05, -0.1], radius: 0.08, strength: 0.5}}
camera: {width: 640, height: 480, au: 500, av: 500}
assumed: {au: 600, av: 560}
estimator: {photometric: surface, surface_degree: 4}
initial: {translation_cm: [-8.0, 6.0, -25.0], rotation_deg: [6.0, -5.0, 12.0]}
control: {error: nonmetric, law: planned, lam: 10, gamma: 10, waypoints: 100}
stop: {tol_v: 1.0e-4, tol_w: 1.0e-4, max_steps: 600}
dt: 0.01
