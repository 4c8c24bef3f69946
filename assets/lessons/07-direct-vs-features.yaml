title: "Direct against feature-based estimation"
summary: >
  The same servoing task with the direct method (all the template's pixels, ESM on (29)–(30)) and with
  a feature-based estimator (SIFT matches associated with the matching likelihood of Blanco et al.).
scenario: paper-fig2-saddle
# This lesson's own image size: 320×240 with the focal lengths halved (the view of the paper's
# 640×480 task at a quarter of the pixels, quick on a laptop in class). Every figure and claim
# of the text is of the run served at these settings: tests/sim/test_lesson_claims.py checks it.
overrides: {camera.width: 320, camera.height: 240, camera.au: 250.0, camera.av: 250.0, assumed.au: 450.0, assumed.av: 400.0}
steps:
  - text: |
      **Two ways to estimate G, e and ρ\*.** The direct method registers every pixel of the template
      by minimising the photometric error of the warp (29) with the illumination model (30): no
      features are extracted or matched. The feature-based baseline detects keypoints, associates
      them with the reference's by nearest neighbour or JCBB under the *matching likelihood* (the
      second paper: the Gaussian density of the innovation, normalising factor included), and fits
      the same parameters to the matches.
    action: {kind: reset}
  - text: |
      **Side by side.** Look at the ε curves near the goal: the direct estimate uses thousands of
      pixels and settles, and the run converges in about 310 steps, under 0.2 mm from the goal. The
      feature-based one is limited by the keypoints' localisation noise: near the goal its ε (12)
      stays several times larger and noisier, and the run ends without converging, more than a
      millimetre away (the table gives the reason).
    action:
      kind: compare
      variants:
        - {name: "direct (29)-(30)", overrides: {}}
        - {name: "feature-based (ML association)", overrides: {estimator.kind: features}}
  - text: |
      **Your turn.** The association's metric and algorithm are scenario fields
      (`estimator.association`: nn / jcbb, `estimator.association_metric`: smd / ml); set them with
      `dvs run paper-fig2-saddle --set estimator.kind=features --set estimator.association=nn`.
