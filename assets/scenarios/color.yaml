description: RGB images with a per-channel colour change during the run (channel mixing in (30)).
world:
  shape: saddle
  color: true
  noise_sigma: 0.5
  lighting_changes:
    - at_step: 10
      ramp_steps: 60
      to: {color_gain: [1.2, 0.9, 0.7], bias: 10}
camera: {width: 640, height: 480, au: 500, av: 500}
assumed: {au: 600, av: 560}
initial: {translation_cm: [-8.0, 6.0, -25.0], rotation_deg: [6.0, -5.0, 12.0]}
estimator: {photometric: gain_bias}
control: {error: nonmetric, law: planned, lam: 10, gamma: 10, waypoints: 100}
stop: {tol_v: 1.0e-4, tol_w: 1.0e-4, max_steps: 600}
dt: 0.01
