"""Lessons stay in step with the live run, on the real view and engine: choosing a
lesson again or Restart starts it over on a fresh run; a scenario switched by hand leaves the lesson,
saying so, and Next then acts on nothing; leaving a lesson clears its comparison, drawings included."""

from __future__ import annotations

import time

from app.lessons_gui import LessonsTab

LESSON = "02-calibration"


def _settled(demo) -> LessonsTab:
    """The tab once the view has seen the latest snapshot and every queued job is applied."""
    tab = demo.viewer.lessons
    for _ in range(2):  # a refresh may queue a job (sync), which the next wait applies
        tab.wait(120)
        demo.viewer.refresh()
    tab.wait(120)
    return tab


def _comparison_drawn(demo, tab: LessonsTab) -> None:
    deadline = time.monotonic() + 180
    while "Variants differ" not in tab.cmp_text.content:  # drawn by the tab's watcher thread
        assert time.monotonic() < deadline, tab.cmp_text.content
        time.sleep(0.1)
    assert "/comparison/0" in demo.viewer.server.scene._handle_from_node_name


def test_a_lesson_restarts_and_a_scenario_switch_by_hand_leaves_it(api, demo):
    eng, nodes = demo.engine, demo.viewer.server.scene._handle_from_node_name
    tab = demo.viewer.lessons
    lesson = tab.lessons[LESSON]
    try:
        tab.open(LESSON)
        tab = _settled(demo)
        opened = eng.snapshot
        assert tab.lesson is lesson and tab.index == 0 and opened.scenario.name == lesson.scenario
        tab.move(1)
        tab = _settled(demo)
        assert tab.index == 1

        tab.restart()  # the Restart button
        tab = _settled(demo)
        assert tab.lesson is lesson and tab.index == 0
        assert eng.snapshot.run > opened.run and eng.snapshot.k == 0  # a fresh run
        assert "step 1 of" in tab.text.content

        tab.open(LESSON)  # chosen again: the same
        tab = _settled(demo)
        assert tab.lesson is lesson and tab.index == 0 and tab.choice.value == lesson.title

        eng.call("update", {"stop.max_steps": 6})  # short variants
        tab.compare_live("path planning off (20)")
        tab.wait(60)
        cmp_id = tab.comparison.id
        _comparison_drawn(demo, tab)

        switched = api.put("/scenario", json={"name": "plane"})  # by hand, over REST
        assert switched.status_code == 200, switched.text
        run = eng.snapshot.run
        tab = _settled(demo)
        assert tab.lesson is None and tab.choice.value == "—"
        assert tab.text.content == f"Left the lesson “{lesson.title}”: the scenario was switched to plane."
        assert tab.comparison is None and tab.cmp_text.content == "_no comparison yet_"
        assert not any(name.startswith("/comparison/") for name in nodes)
        assert api.get(f"/comparisons/{cmp_id}").status_code == 404

        tab.move(1)  # Next, with no lesson: nothing happens to the live run
        tab = _settled(demo)
        assert (eng.snapshot.scenario.name, eng.snapshot.run) == ("plane", run)

        tab.open(LESSON)
        tab = _settled(demo)
        assert tab.lesson is lesson
        tab.choice.value = "—"  # the chooser set back by the user: leaves the lesson
        tab = _settled(demo)
        assert tab.lesson is None and "Choose a lesson" in tab.text.content
    finally:
        demo.engine.call("select", ("plane", None))
        _settled(demo)
