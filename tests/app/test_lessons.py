"""Lessons: validated data files beside the scenarios, listed over REST, compared from the tab (what
their texts claim is checked in tests/sim/test_lesson_claims.py)."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import yaml
from test_viewer_messages import send, until, viewer_socket

from dvs_core.lessons import LESSON_DIR, list_lessons, load_lesson

EQUATION = re.compile(r"\((4|9|12|16|20|24|26|27|28|29|30)\)")


def test_shipped_lessons_are_valid_and_cite_the_paper():
    names = list_lessons()
    assert len(names) >= 6
    kinds = set()
    for name in names:
        lesson = load_lesson(name)
        assert lesson.name == name and lesson.title and lesson.steps
        assert EQUATION.search(" ".join(s.text for s in lesson.steps)), f"{name} cites no equation"
        kinds |= {s.action.kind for s in lesson.steps if s.action}
    assert {"set", "start", "compare"} <= kinds


def _write(tmp_path, data: dict):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    return path


GOOD = {"title": "t", "summary": "s", "scenario": "plane", "steps": [{"text": "look at (12)"}]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"scenario": "atlantis"}, "unknown scenario 'atlantis'"),
        ({"typo": 1}, "typo"),  # extra="forbid"
        ({"steps": []}, "at least 1"),
        ({"steps": [{"text": "x", "action": {"kind": "set", "overrides": {"control.lam": -1}}}]}, "step 1"),
        ({"steps": [{"text": "x", "action": {"kind": "set", "overrides": {"no.key": 1}}}]}, "no.key"),
        ({"steps": [{"text": "x", "action": {"kind": "set"}}]}, "needs overrides"),
        ({"steps": [{"text": "x", "action": {"kind": "jump"}}]}, "kind"),
        (
            {"steps": [{"text": "x", "action": {"kind": "compare", "variants": [{"name": "a"}]}}]},
            "at least 2",
        ),
        (
            {
                "steps": [
                    {"text": "x", "action": {"kind": "start", "variants": [{"name": "a"}, {"name": "b"}]}}
                ]
            },
            "variants belong",
        ),
        (
            {
                "steps": [
                    {"text": "x", "action": {"kind": "set", "overrides": {"control.law": "proportional"}}},
                    {
                        "text": "y",
                        "action": {
                            "kind": "compare",
                            "variants": [{"name": "a"}, {"name": "b", "overrides": {"control.gamma": 5000}}],
                        },
                    },
                ]
            },
            r"(?s)step 2: variant 'b'.*control.gamma",
        ),
    ],
)
def test_a_bad_lesson_file_is_rejected_with_a_clear_message(tmp_path, change, message):
    assert load_lesson(_write(tmp_path, GOOD)).steps[0].text == "look at (12)"
    with pytest.raises(ValueError, match=message):
        load_lesson(_write(tmp_path, {**GOOD, **change}))


def test_unknown_lesson_names_the_choices():
    with pytest.raises(ValueError, match="01-fig2"):
        load_lesson("nope")
    assert (LESSON_DIR / "01-fig2.yaml").exists()


def test_settings_at_a_step_restore_when_going_back():
    lesson = load_lesson("02-calibration")
    base = lesson.base()
    assert (base.assumed.au, base.assumed.av) == (450.0, 400.0)  # the paper's K̂, at the lesson's 320×240
    assert lesson.settings_at(0, base) == {"assumed.au": 250.0, "assumed.av": 250.0}  # K̂ = K
    assert lesson.settings_at(len(lesson.steps) - 1, base) == {"assumed.au": 450.0, "assumed.av": 400.0}
    plan = load_lesson("04-path-planning")
    assert plan.settings_at(0, plan.base()) == {"control.law": "planned"}  # before the step that sets it
    assert plan.settings_at(2, plan.base()) == {"control.law": "proportional"}


def test_lessons_over_rest(api):
    listed = api.get("/lessons").json()
    assert [x["name"] for x in listed] == list_lessons()
    for x in listed:
        assert x["error"] == "" and x["steps"] >= 2 and x["title"]
    cal = next(x for x in listed if x["name"] == "02-calibration")
    assert cal["scenario"] == "paper-fig2-saddle" and cal["comparisons"] == 1
    one = api.get("/lessons/02-calibration").json()
    compare = next(s["action"] for s in one["steps"] if s["action"] and s["action"]["kind"] == "compare")
    assert [v["name"] for v in compare["variants"]] == ["K̂ = K", "K̂ +80 %"]
    r = api.get("/lessons/nope")
    assert r.status_code == 422 and "01-fig2" in str(r.json()["detail"])  # names only, never a path
    assert "lessons" in api.get("/openapi.json").json()["paths"]["/lessons"]["get"]["tags"]


def test_compare_the_live_settings_from_the_tab(api, demo):
    """The tab's "Compare with the live settings": the live task against one preset change."""
    tab = demo.viewer.lessons
    demo.engine.call("update", {"stop.max_steps": 6})  # a live key: short variants
    try:
        tab.compare_live("path planning off (20)")
        tab.wait(60)
        rec = tab.comparison
        deadline = time.monotonic() + 120
        while rec.status == "running":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        live, changed = rec.comparison().results
        assert (live.scenario["control"]["law"], changed.scenario["control"]["law"]) == (
            "planned",
            "proportional",
        )
        assert live.steps == changed.steps == 6
        np.testing.assert_allclose(live.arrays["t_err"][0], changed.arrays["t_err"][0], atol=1e-12)
        deadline = time.monotonic() + 30
        while "Variants differ" not in tab.cmp_text.content:  # the table, drawn by the watcher thread
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert "live settings (blue)" in tab.cmp_text.content and "off (20) (red)" in tab.cmp_text.content
        assert "| why it ended |" in tab.cmp_text.content and live.reason in tab.cmp_text.content
        nodes = demo.viewer.server.scene._handle_from_node_name
        assert "/comparison/0" in nodes and "/comparison/1" in nodes
        assert [len(nodes[f"/comparison/{i}"].points) for i in (0, 1)] == [5, 5]  # 6 centres, whole
        tab.replay_slider.value = 2  # the comparison replayed at step 2: both trajectories cut there
        assert [len(nodes[f"/comparison/{i}"].points) for i in (0, 1)] == [2, 2]
        buttons = tab.replay_player.buttons._impl.uuid
        with viewer_socket(demo) as ws:  # a viewer's ◀, then Play to the end
            send(ws, "GuiUpdateMessage", uuid=buttons, updates={"value": "◀"})
            until(lambda: tab.replay_slider.value == 1, "one step back")
            send(ws, "GuiUpdateMessage", uuid=buttons, updates={"value": "Play"})
            until(lambda: tab.replay_slider.value == 5 and not tab.replay_player.playing, "Play to the end")
        assert [len(nodes[f"/comparison/{i}"].points) for i in (0, 1)] == [5, 5]
        tab.manager.delete(rec.id)
    finally:
        demo.engine.call("select", ("plane", None))
