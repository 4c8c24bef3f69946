title: "Planar against parallax model on the saddle"
summary: >
  The saddle is not a plane. The warp (29) with the parallax field ρ* fits it; forcing ρ* = 0 (a
  homography only) leaves a residual that the controller cannot remove.
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0}
steps:
  - text: |
      **The model.** The warp (29) maps p\* to p ∝ G p\* + ρ\*(p\*) e: a homography G of a plane Π
      plus, for each pixel, its parallax ρ\* with respect to Π along the epipole e. On a plane
      ρ\* ≡ 0 and (29) is a homography; on the saddle ρ\* is a smooth non-zero field, estimated
      once for the reference image and refined over the run. The control error (12) uses ρ\* e' in
      its translation part; with ρ\* = 0 it reduces to the plane-based error (9).
    action: {kind: reset}
  - text: |
      **Side by side.** Parallax on against off, same start. The planar model cannot fit the
      saddle: the surface's relief is left in the residuals, which the estimator's self-check reads
      as a local misregistration. So the planar run is refused at its first step, before the robot
      moves (the table gives the reason), rather than servoing on an estimate it knows to be wrong;
      the parallax model converges, under 0.2 mm from the goal.
    action:
      kind: compare
      variants:
        - {name: "parallax ρ* (29)", overrides: {estimator.parallax: "on"}}
        - {name: "planar (ρ* = 0)", overrides: {estimator.parallax: "off"}}
  - text: |
      **Your turn.** In *Settings → Method*, set *Parallax ρ\** to `off` and press Start: the status
      line says why the run stops at once; the photometric error image shows the residual that
      follows the saddle's relief.
