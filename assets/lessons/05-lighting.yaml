title: "A lighting change with and without the photometric model (30)"
summary: >
  While the camera servos, the light moves, dims and a local spot appears. The photometric model (30)
  — a smooth gain surface S and a bias β — absorbs the change; a global gain and bias alone do not.
scenario: lighting-change
steps:
  - text: |
      **Brightness constancy does not hold.** From step 20 the light moves and dims (×0.8, +20 grey
      levels) and a spot light appears, over 80 steps. The direct method compares grey levels, so
      it must model the change: (30) writes the current image as S • I + β, where the gain S is a
      smooth surface over the template (here a degree-4 polynomial) and β a bias, estimated with
      the geometry in the same ESM problem.
    action: {kind: reset}
  - text: |
      **Run it** and watch the photometric error image while the light changes: the residual stays
      small, because S follows the spot and the shading.
    action: {kind: start}
  - text: |
      **Side by side.** The full model (30) against a global gain and bias only (S constant).
      The global model cannot explain the spot and the moving shading: the unexplained residual
      biases the registration, so both runs "converge" but the global one stops about a centimetre
      from the goal with a residual RMS five times larger (measured at 640×480: 9.6 mm / 0.55°,
      RMS 10 grey levels, against 0.44 mm / 0.03°, RMS 1.8 with the gain surface).
    action:
      kind: compare
      variants:
        - {name: "gain surface S (30)", overrides: {}}
        - {name: "global gain + bias", overrides: {estimator.photometric: gain_bias}}
  - text: |
      **Your turn.** In *Settings → Lighting*, move the spot or change the gain while the run plays
      (the lighting is live), or set *Photometric (30)* to `none` and watch the registration fail.
