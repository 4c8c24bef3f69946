title: "Three control errors at a large rotation: (12), (9) and the pose oracle (4)"
summary: >
  A 71° initial rotation is servoed with the nonmetric error (12), the plane-based error (9) and the
  pose-based error (4), which needs the true pose (here an oracle from the simulator).
scenario: paper-fig2-saddle
overrides: {initial.rotation_deg: [10.0, -10.0, 70.0]}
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
      converge; (9) takes longest, (4) ends closest (it is given the true pose). Measured at
      320×240: (12) 328 steps, 0.26 mm; (9) 461 steps, 0.22 mm; (4) 220 steps, 0.006 mm.
    action:
      kind: compare
      variants:
        - {name: "nonmetric (12)", overrides: {}}
        - {name: "plane (9)", overrides: {control.error: plane}}
        - {name: "pose oracle (4)", overrides: {control.error: pose}}
  - text: |
      **Your turn.** In *Settings → Method*, the control error can also be the modified error (16),
      whose translation uses the epipole only (Remark 3.2). Choose it and press Start.
