title: "The paper's Fig. 2: servoing on an unknown saddle"
summary: >
  The camera starts 66 cm / 34° from the reference pose, with K̂ 80 % / 60 % off, and returns to it
  using only images: the control error (12) is built from the estimated G, e and ρ* of (29).
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0}
steps:
  - text: |
      **The set-up.** The reference image I\* (left panel, with the template box) was taken at the goal
      pose c\* (green frustum). The current camera c (blue frustum) starts 66 cm and 34° away.

      The method is given only the images, the template and the *assumed* intrinsics K̂
      (αu = 450, αv = 400 px at this lesson's 320×240 images; the true focal length is 250 px: 80 % and
      60 % off). Nothing tells it the saddle's shape or
      distance: it estimates the projective parameters G, e and the parallax ρ\* of the warp (29) by
      ESM, and from them the control error ε (12). Look at the initial current image: the object is
      off-centre, rotated and far smaller than in I\*.
    action: {kind: reset}
  - text: |
      **Run it.** Watch the control point p\* (red cross in I\*). Its *planned* path (green) is the
      straight image line of the path planning (24)/(26); the *actual* path (blue) follows it, a few
      pixels behind — this is Fig. 2(b). The variable gain λ(‖ε‖) of (28) is small while the error
      is large: in the v chart the speed starts at about 0.4 m/s and builds up to its 1 m/s limit
      over the first 50 steps instead of jumping there.
    action: {kind: start}
  - text: |
      **The end.** The run stops when ‖ε_v‖ and ‖ε_ω‖ fall below the tolerances (status line). Read
      the final pose error: under 0.2 mm and a tenth of a degree, as in the paper (here after about
      310 steps). That chart is ground truth,
      which the method never sees: ε (12) vanishes only at the reference pose (Theorem 3.1), so
      driving the image error to zero brings the camera home.
  - text: |
      **Try it yourself.** In *Settings*, change λ and γ of (28) while the run plays (they are live),
      or turn *Path planning* off (a reset) and press Start: the control point no longer follows a
      straight line. Lesson 4 compares both side by side.
    action: {kind: pause}
