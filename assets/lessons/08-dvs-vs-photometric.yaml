title: "Why the nonmetric error converges from farther than the photometric one"
summary: >
  Direct visual servoing against the baseline of the direct methods, photometric visual servoing
  (Collewet & Marchand 2011): the same plane, the same calibrated camera, a near and a far start.
scenario: plane
# This lesson's own image size: 320×240 with the focal lengths halved, and K̂ = K: only the
# displacement differs between the runs. Every figure and claim of the text is of the run served at
# these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 250.0, assumed.av: 250.0, world.texture: astronaut}
steps:
  - text: |
      **Two direct methods.** Both use the image intensities and no features. *Photometric visual
      servoing* takes the image itself as the feature, s = I, and commands
      ξ = −λ (H + μ diag H)⁻¹ Lᵀ (I − I\*) with the luminance's interaction matrix
      L = −∇Iᵀ L_x: the image gradient times the point matrix, at an *assumed* depth Z for every
      pixel (no depth is measured). *Direct visual servoing* first estimates the warp (29) — G, e and
      ρ\* — by registering the template (32), then controls the nonmetric error (12) built from them.
    action: {kind: reset}
  - text: |
      **A far start.** 22 cm and 16° from the goal. Direct visual servoing converges in about 260
      steps, under 0.5 mm from the goal. Photometric visual servoing spends its budget of 600 steps
      and ends more than 1 cm away: its law is a linearisation of the image, valid while the image
      moves less than the scale of the texture's gradients. Farther, I − I\* does not point to the
      goal, and the cost Σ(I − I\*)² has valleys that lead elsewhere: the RMS of I − I\* is still more
      than a quarter of its start value when the budget ends.
    action:
      kind: compare
      variants:
        - {name: "DVS (12), far", overrides: {}}
        - {name: "photometric, far", overrides: {method: photometric}}
  - text: |
      **Why DVS goes farther.** Its estimation (32) is a coarse-to-fine registration started from a
      global match, so it recovers G, e and ρ\* for a motion of many pixels; the error (12) made of
      them is smooth in the pose, nearly a pose error, and the law (27) drives it down along the
      planned path (24). The image enters only through the estimate. Now a start 4 times nearer.
    action:
      kind: set
      overrides: {initial.translation_cm: [2.0, -1.5, -5.0], initial.rotation_deg: [1.5, -1.0, 4.0]}
  - text: |
      **A near start.** 5.6 cm and 4.4°. Both methods converge, under 0.5 mm from the goal.
      Photometric visual servoing is the quicker here, in about 85 steps against about 225: near
      the goal its linearisation holds and each step is nearly a Gauss–Newton step on the whole
      image, while the planned law (27) of DVS takes its T = 100 waypoints by design.
    action:
      kind: compare
      variants:
        - {name: "DVS (12), near", overrides: {}}
        - {name: "photometric, near", overrides: {method: photometric}}
  - text: |
      **Your turn.** Go back to the first step (the far start), set *Method* to `photometric` in
      *Settings → Method* and press Start: the error image I − I\* shrinks but does not clear. The
      maps of both domains, over 210 starts, are `dvs bench domain`.
