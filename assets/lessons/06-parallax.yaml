title: "Planar against parallax model on the saddle"
summary: >
  The saddle is not a plane. The warp (29) with the parallax field ρ* fits it; forcing ρ* = 0 (a
  homography only) leaves a residual that the controller cannot remove.
scenario: paper-fig2-saddle
steps:
  - text: |
      **The model.** The warp (29) maps p\* to p ∝ G p\* + ρ\*(p\*) e: a homography G of a plane Π
      plus, for each pixel, its parallax ρ\* with respect to Π along the epipole e. On a plane
      ρ\* ≡ 0 and (29) is a homography; on the saddle ρ\* is a smooth non-zero field, estimated
      once for the reference image and refined over the run. The control error (12) uses ρ\* e' in
      its translation part; with ρ\* = 0 it reduces to the plane-based error (9).
    action: {kind: reset}
  - text: |
      **Side by side.** Parallax on against off, same start. Look at the RMS grey-level error: the
      planar model cannot fit the saddle, so its registration residual stays about twice as high
      (the surface's relief is left unexplained). Near the goal its ε oscillates around 10⁻³ and
      never meets the stopping tolerance: the run ends on the step budget, while the parallax model
      converges. Measured at 320×240: parallax 323 steps, 0.21 mm, RMS 0.8; planar 600 steps
      (budget), 0.23 mm / 0.055°, RMS 1.6 grey levels.
    action:
      kind: compare
      variants:
        - {name: "parallax ρ* (29)", overrides: {estimator.parallax: "on"}}
        - {name: "planar (ρ* = 0)", overrides: {estimator.parallax: "off"}}
  - text: |
      **Your turn.** In *Settings → Method*, set *Parallax ρ\** to `off` and press Start; watch the
      photometric error image: the residual follows the saddle's relief.
