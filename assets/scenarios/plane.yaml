description: "A textured plane (rho* = 0 everywhere); the planar model is detected and used."
world: {shape: plane, size: 0.5, distance: 1.0, texture: marble, noise_sigma: 0.5}
camera: {width: 640, height: 480, au: 500, av: 500}
assumed: {au: 550, av: 520}
initial: {translation_cm: [8.0, -6.0, -20.0], rotation_deg: [5.0, -4.0, 15.0]}
control: {error: nonmetric, law: planned, lam: 10, gamma: 10, waypoints: 100}
stop: {tol_v: 1.0e-4, tol_w: 1.0e-4, max_steps: 600}
dt: 0.01
