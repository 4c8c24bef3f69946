title: "Calibration errors: same end pose, different path"
summary: >
  A wrong K̂ does not move the equilibrium of (12) — the camera still returns to the reference pose —
  but it bends the path the camera takes to get there.
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0}
steps:
  - text: |
      **Why calibration barely matters.** K̂ enters the control error (12) only through
      m\*' = K̂⁻¹p\* and e' = K̂⁻¹e. At the goal G = I and e = 0 whatever K̂ is, so ε = 0 is
      the same pose for any K̂ (Theorem 3.1, Remark 3.1: no metric information is used). Away from the
      goal, a wrong K̂ distorts ε, hence the velocities of (20), hence the path.

      This step sets K̂ = K (αu = αv = 250 px, the true focal length at this lesson's 320×240 images).
    action: {kind: set, overrides: {assumed.au: 250.0, assumed.av: 250.0}}
  - text: |
      **A perfectly calibrated run.** Press *Next* to start it and look at the camera trajectory in
      the 3-D view and the final error in the status line.
    action: {kind: start}
  - text: |
      **K̂ +80 %.** Now the same task is run twice from the same start, side by side: K̂ = K and
      K̂ = 1.8 K (450 px). Both converge to within 0.2 mm of the reference pose,
      along visibly different camera trajectories (3-D view, one colour per variant: up to about 4.5 cm
      apart on the way). The error curves below show both converge; their shapes differ because
      ε (12) is computed with a different K̂.
    action:
      kind: compare
      variants:
        - {name: "K̂ = K", overrides: {assumed.au: 250.0, assumed.av: 250.0}}
        - {name: "K̂ +80 %", overrides: {assumed.au: 450.0, assumed.av: 450.0}}
  - text: |
      **Live.** K̂ is a live setting: in *Settings → Calibration K̂*, change αu while the run plays.
      The path bends, the end pose does not move. This step restores the paper's K̂ (80 % / 60 % off: 450 / 400 px).
    action: {kind: set, overrides: {assumed.au: 450.0, assumed.av: 400.0}}
