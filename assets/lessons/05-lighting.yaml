title: "A lighting change with and without the photometric model (30)"
summary: >
  While the camera servos, the light moves, dims and a local spot appears. The photometric model (30)
  — a smooth gain surface S and a bias β — absorbs the change; a global gain and bias alone do not.
scenario: lighting-change
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 300.0, assumed.av: 280.0}
steps:
  - text: |
      **Brightness constancy does not hold.** From step 20 the light moves and dims (×0.8, +20 grey
      levels) and a spot light appears, over 80 steps. The direct method compares grey levels, so
      it must model the change: (30) writes the current image as S • I + β, where the gain S is a
      smooth surface over the template (here a degree-4 polynomial) and β a bias, estimated with
      the geometry in the same ESM problem.
    action: {kind: reset}
  - text: |
      **Run it** and watch the photometric error image and the RMS chart while the light changes: the
      residual stays small (the RMS falls from about 3.3 to about 1.8 grey levels and never climbs
      back to its start while the light changes), because S follows the spot and the shading. The run converges about 1.7 mm and 0.1° from the goal: the change
      of light costs some accuracy, not the task.
    action: {kind: start}
  - text: |
      **Side by side.** The full model (30) against a global gain and bias only (S constant).
      The global model cannot explain the spot and the moving shading: once the light starts to
      change, the residual it leaves grows until the divergence watch stops the robot, at about
      step 75, several centimetres from the goal (the table gives the reason: "the registration is
      diverging"), while the gain surface converges.
    action:
      kind: compare
      variants:
        - {name: "gain surface S (30)", overrides: {}}
        - {name: "global gain + bias", overrides: {estimator.photometric: gain_bias}}
  - text: |
      **Your turn.** In *Settings → Lighting*, move the spot or change the gain while the run plays
      (the lighting is live), or set *Photometric (30)* to `none` and watch the registration fail.
