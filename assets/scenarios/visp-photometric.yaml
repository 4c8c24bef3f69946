description: >
  ViSP's photometric visual servoing example (example/direct-visual-servoing/photometricVisualServoing.cpp):
  a 320x240 camera, px = py = 870, K-hat = K; a photograph on a 0.6 m plane at 1 m, black around it;
  start cMo = (0, 0, 1.2 m, thetau = 15, -5, 20 deg); the luminance feature at Z = 1 with a 10-pixel
  border, lambda = 30, Levenberg-Marquardt (mu 0.01, then 0.0001 after 89 steps), 0.04 s steps, stop
  when the sum of (I - I*)^2 is at most 1e4. ViSP's own image, Klimt's painting, is not shipped.
  The same case by direct visual servoing: --set method=dvs.
method: photometric
world: {shape: plane, size: 0.6, distance: 1.0, texture: astronaut, background: false, noise_sigma: 0.0}
camera: {width: 320, height: 240, au: 870, av: 870, u0: 160, v0: 120}
assumed: {au: 870, av: 870, u0: 160, v0: 120}
initial: {translation_cm: [-15.523, -28.592, -15.506], rotation_deg: [-15.0, 5.0, -20.0]}
photometric: {law: levenberg_marquardt, gain: 30, mu: 0.01, mu_final: 0.0001, mu_steps: 89, depth: 1.0, border: 10, sse_threshold: 10000}
stop: {max_steps: 400}
dt: 0.04
