title: "Path planning on and off: the control point's straight path (Fig. 2(b))"
summary: >
  With the planned law (24)/(26)–(27) the control point follows a straight image line and the camera
  arrives in T steps; with the proportional law (20) alone the error decays exponentially.
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0}
steps:
  - text: |
      **Planning.** The planned law shapes the error over time: ε\*(t) of (24)/(26) takes the control
      point along the straight image line from its start to p\* in T = 100 steps, and (27) tracks
      it with a feed-forward term. Without it, (20) commands v = λ_v ε_v, ω = λ_ω ε_ω: the error
      shrinks exponentially and the control point moves along a curve.
    action: {kind: reset}
  - text: |
      **Side by side.** Planned against proportional, from the same start. In the image panel the
      planned control point (blue) stays nearer the straight line (on average about 3 px from it)
      than the proportional one (red), with the same gain λ = 10, which bows away from it (about
      5 px). Both converge, in about 300 steps. In the velocity charts the proportional run starts
      at its largest velocities (v at its 1 m/s limit, ω at its peak: the initial error is the
      largest), while the planned one starts at about 0.4 m/s and builds up to the limit over about
      50 steps as it follows its path of T steps.
    action:
      kind: compare
      variants:
        - {name: "planned (24)/(26)", overrides: {}}
        - {name: "proportional (20)", overrides: {control.law: proportional}}
  - text: |
      **Live.** This step turns planning off in the live run (a reset); press *Start* in the panel
      above and watch the control point's path (blue) in the current image.
    action: {kind: set, overrides: {control.law: proportional}}
  - text: |
      **And back on.** Planning is on again (a reset). Press *Start* and compare.
    action: {kind: set, overrides: {control.law: planned}}
