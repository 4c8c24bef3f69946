"""The README's screenshots: a lesson, a side-by-side comparison, the charts, a replay and a video
frame, JPEG, each under 200 kB.

    python -m app.screenshots [--out docs/img] [--lesson 04-path-planning] [--steps 120]
                              [--only lesson|replay] [--prefix 08-] [--set K=V ...]

One real demonstrator (the engine flat out, the viser view, the REST API on free loopback ports)
and one headless Chromium.  The lesson is opened in the Lessons tab and the live run played for
``--steps`` steps at its first step: ``lesson.jpg`` (the View tab: the lesson's card over the 3-D
view with its legend-coloured cameras, trajectory and p*, beside the image panels).  Then Next
until the lesson's first comparison step; once the comparison is done: ``comparison.jpg`` (each
variant's trajectory in its colour, the control-point paths and the error curves with a legend
naming the variants).  By default the
images are 320×240 with the focal lengths halved (the paper's task at half size, so the comparison
takes minutes, not tens of minutes, on two cores).  ``charts.jpg``: the page opened at step 0, then
the Fig. 2 run started and paused after ``--steps`` steps (the charts drawn in that flow);
``replay.jpg``: the Replay folder showing step REPLAYED of it; ``video.jpg``: that step's frame of
the run's video (``GET /video.mp4``).
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

from PIL import Image

from dvs_core.scenarios import add_overrides_argument, parse_assignments, small_images

from .browser import Browser
from .serve import Demo, free_port

HIDE_NOTICE = """[...document.querySelectorAll('div')]
  .filter(d => d.innerText && d.innerText.startsWith('Software WebGL') && d.offsetHeight < 200)
  .forEach(d => d.style.display = 'none'); true"""

HALF = small_images(450.0, 400.0)  # the paper's Fig. 2 task at half size: K̂ 450 / 400 px (its 900 / 800)
MAX_BYTES = 200_000
WIDTH, HEIGHT = 1400, 860


def jpeg(png: bytes, max_bytes: int = MAX_BYTES) -> bytes:
    """The screenshot as a JPEG under ``max_bytes`` (the best quality that fits)."""
    img = Image.open(io.BytesIO(png)).convert("RGB")
    for quality in range(90, 30, -5):
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=quality, optimize=True)
        if buf.tell() < max_bytes:
            return buf.getvalue()
    raise ValueError(f"the screenshot does not fit in {max_bytes} bytes even at JPEG quality 35")


def _save(b: Browser, path: Path) -> None:
    b.evaluate(HIDE_NOTICE)
    time.sleep(1.0)
    path.write_bytes(jpeg(b.screenshot()))
    print(f"{path}: {path.stat().st_size / 1000:.0f} kB")


def take(demo: Demo, out: Path, lesson: str, steps: int, prefix: str = "") -> list[Path]:
    tab, eng = demo.viewer.lessons, demo.engine
    compare_at = next(
        i for i, s in enumerate(tab.lessons[lesson].steps) if s.action and s.action.kind == "compare"
    )
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{prefix}lesson.jpg", out / f"{prefix}comparison.jpg"]
    with Browser(width=WIDTH, height=HEIGHT, timeout=120) as b:
        b.open(demo.viewer_url)
        b.wait_for("document.body.innerText.includes('Connected')")
        b.select_tab("Lessons")
        tab.open(lesson)
        tab.wait(120)
        n_steps = len(tab.lessons[lesson].steps)
        b.wait_for(f"document.body.innerText.includes('step 1 of {n_steps}')", timeout=60)
        b.select_tab("View")  # the lesson card over the 3-D view, beside the images it speaks of
        eng.call("start")
        eng.wait(lambda s: s.k >= steps or not s.playing, timeout=900)
        eng.call("pause")
        time.sleep(4.0)  # the last images, the charts and the scene
        _save(b, paths[0])
        b.select_tab("Lessons")
        for _ in range(compare_at):
            tab.move(1)
        tab.wait(120)
        deadline = time.monotonic() + 1800
        while tab.comparison is None or tab.comparison.status == "running":
            if time.monotonic() > deadline:
                raise TimeoutError("the comparison did not finish")
            time.sleep(1.0)
        if tab.comparison.status != "done":
            raise RuntimeError(f"the comparison {tab.comparison.status}")
        b.wait_for("document.querySelectorAll('.u-legend').length > 5", timeout=60)
        # the panel scrolled to the |t| chart's legend: the paths image and the table above it
        b.evaluate("[...document.querySelectorAll('.u-legend')].at(-2).scrollIntoView({block: 'end'}); true")
        time.sleep(4.0)
        _save(b, paths[1])
    return paths


REPLAYED = 60  # the step replay.jpg and video.jpg show


def take_replay(demo: Demo, out: Path, steps: int) -> list[Path]:
    """charts.jpg (the charts after a Start from step 0, the page open before it), replay.jpg (the
    Replay folder on a past step) and video.jpg (that step in the run's video)."""
    import imageio_ffmpeg
    import numpy as np

    from dvs_core.sim.replay import frame_steps

    from .replay_view import VIDEO_FPS, video_bytes

    eng = demo.engine
    demo.viewer.lessons.choice.value = "—"  # type: ignore[misc]  # leave the lesson, as a user does
    demo.viewer.lessons.wait(120)
    eng.call("select", ("paper-fig2-saddle", None))  # a fresh run
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "charts.jpg", out / "replay.jpg", out / "video.jpg"]
    with Browser(width=WIDTH, height=HEIGHT, timeout=120) as b:
        b.open(demo.viewer_url)  # at step 0, then Start: the charts must draw in this flow too
        b.wait_for("document.body.innerText.includes('Connected')")
        b.fold("3-D view legend", "Keys:", shown=False)  # folded: the images show
        eng.call("start")
        eng.wait(lambda s: s.k >= steps or not s.playing, timeout=900)
        eng.call("pause")
        b.wait_for("document.querySelectorAll('.u-legend').length >= 5", timeout=60)
        b.evaluate("[...document.querySelectorAll('.u-legend')].at(1).scrollIntoView({block: 'end'}); true")
        b.send("Input.dispatchMouseEvent", type="mouseMoved", x=1, y=1)
        time.sleep(3.0)
        _save(b, paths[0])
        b.evaluate("document.querySelector('[data-dvs-playing]').scrollIntoView({block: 'start'}); true")
        b.fold("Replay: step slider, slow motion, video", "Export video (MP4)", shown=True)
        demo.viewer.replay.show(REPLAYED)
        b.wait_for(f"document.body.innerText.includes('replay of step {REPLAYED} ')", timeout=60)
        b.send("Input.dispatchMouseEvent", type="mouseMoved", x=1, y=1)  # no hover tooltip
        time.sleep(3.0)
        _save(b, paths[1])
    with tempfile.TemporaryDirectory() as folder_:
        video = Path(folder_) / "run.mp4"
        video.write_bytes(video_bytes(eng))
        at = frame_steps(eng.snapshot.telemetry()["t"], VIDEO_FPS).index(REPLAYED)
        reader = imageio_ffmpeg.read_frames(str(video))
        w, h = next(reader)["size"]
        frame = next(f for i, f in enumerate(reader) if i == at)
    img = Image.fromarray(np.frombuffer(frame, np.uint8).reshape(h, w, 3))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    paths[2].write_bytes(jpeg(buf.getvalue()))
    print(f"{paths[2]}: {paths[2].stat().st_size / 1000:.0f} kB")
    return paths


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.screenshots", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("docs/img"))
    p.add_argument("--lesson", default="04-path-planning")
    p.add_argument("--steps", type=int, default=120, help="live steps played before the lesson shot")
    p.add_argument(
        "--only",
        choices=("all", "lesson", "replay"),
        default="all",
        help="lesson: the lesson's two only; replay: the last three only",
    )
    p.add_argument("--prefix", default="", help="before the lesson's two file names, e.g. 08-")
    add_overrides_argument(p, help="override a scenario field (after the half-size defaults)")
    args = p.parse_args(argv)
    overrides = HALF | parse_assignments(args.overrides)
    demo = Demo(
        "paper-fig2-saddle", viser_port=free_port(), api_port=free_port(), rate=0, overrides=overrides
    )
    try:
        demo.start(play=False)
        if args.only in ("all", "lesson"):
            take(demo, args.out, args.lesson, args.steps, args.prefix)
        if args.only in ("all", "replay"):
            take_replay(demo, args.out, max(args.steps, REPLAYED + 1))
    finally:
        demo.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
