title: "Path planning on and off: the control point's straight path (Fig. 2(b))"
summary: >
  With the planned law (24)/(26)–(27) the control point follows a straight image line and the camera
  arrives in T steps; with the proportional law (20) alone the error decays exponentially.
scenario: paper-fig2-saddle
steps:
  - text: |
      **Planning.** The planned law shapes the error over time: ε\*(t) of (24)/(26) takes the control
      point along the straight image line from its start to p\* in T = 100 steps, and (27) tracks
      it with a feed-forward term. Without it, (20) commands v = λ_v ε_v, ω = λ_ω ε_ω: the error
      shrinks exponentially, the control point moves along a curve, and the big initial error makes
      the first velocities the largest.
    action: {kind: reset}
  - text: |
      **Side by side.** Planned against proportional, from the same start. In the image panel the
      planned control point (blue) stays near the straight line, a little behind its plan; the
      proportional one (red), with the same gain λ = 10, bows away from it. The error charts show
      the proportional run's exponential decay, with its largest velocities at the start, against
      the planned run's steady approach along its path of T steps.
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
