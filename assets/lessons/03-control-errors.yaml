title: "Three control errors at a large rotation: (12), (9) and the pose oracle (4)"
summary: >
  A 71° initial rotation is servoed with the nonmetric error (12), the plane-based error (9) and the
  pose-based error (4), which needs the true pose (here an oracle from the simulator).
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0, initial.rotation_deg: [10.0, -10.0, 70.0]}
steps:
  - text: |
      **Three errors.** The pose-based error (4) uses the translation t and the axis-angle θu of the
      true pose: it needs a metric model of the object (here the simulator's ground truth, an
      oracle). The plane-based error (9) needs no metric information, but assumes the object is the
      plane Π, i.e. drops the parallax term ρ\* e. The nonmetric error (12) keeps it: it generalises
      (9) to non-planar objects (Corollary 3.1) and is isomorphic to the pose near the goal for the
      largest domain of rotations (Theorem 3.1).

      The camera starts rotated by 71° (mostly about the optical axis) and 66 cm away.
    action: {kind: reset}
  - text: |
      **Side by side.** The three errors servo the same task from the same start. Look at the 3-D
      view: with (4) the camera centre goes in a straight line (t is controlled directly); with (9)
      and (12) it curves, because they control the image of the object, not the camera. All three
      converge: (12) and (9) in 300 steps or more, under 0.2 mm from the goal; (4), given the
      true pose, is the fastest (about 225 steps) and ends closest (within 0.01 mm).
    action:
      kind: compare
      variants:
        - {name: "nonmetric (12)", overrides: {}}
        - {name: "plane (9)", overrides: {control.error: plane}}
        - {name: "pose oracle (4)", overrides: {control.error: pose}}
  - text: |
      **Your turn.** In *Settings → Method*, the control error can also be the modified error (16),
      whose translation uses the epipole only (Remark 3.2). Choose it and press Start.
