"""Comparisons kept in a data folder: a new manager lists them with the same figure and CSV bytes, the
queued ones resume, one a stop cut short is ``interrupted``, and the ones past their age go, said."""

from __future__ import annotations

import time

import pytest
from test_run_store import LONG, SHORT, wait_for

from app.compare import ComparisonManager
from app.run_store import INTERRUPTED
from app.runs import NotReady
from dvs_core.scenarios import load_scenario
from dvs_core.sim.compare import ComparisonSpec, Variant

TWO = ComparisonSpec(
    variants=[Variant(name="planned"), Variant(name="(20)", overrides={"control.law": "proportional"})]
)


def ended(manager: ComparisonManager, cid: str) -> dict:
    return wait_for(
        lambda: (d := manager.get(cid).describe())["status"] != "running" and d, f"comparison {cid}"
    )


def test_a_new_manager_serves_the_stored_comparison_byte_for_byte(tmp_path, small):
    base = load_scenario("plane").with_overrides({**small, **SHORT})
    first = ComparisonManager(data_dir=tmp_path, max_stored=None)
    cid = first.submit(base, TWO).id
    before = ended(first, cid)
    assert before["status"] == "done" and before["reason"] == "", before
    assert [v["summary"]["steps"] for v in before["variants"]] == [5, 5]
    png, csv = first.artefact(cid, "figure"), first.artefact(cid, "csv")
    assert png.startswith(b"\x89PNG") and csv.decode().splitlines()[0].startswith("variant,k,")
    assert len(csv.decode().splitlines()) == 1 + 2 * 5  # a row per variant and step
    assert [r.steps for r in first.get(cid).comparison().results] == [5, 5]  # in memory while fresh
    first.close()

    again = ComparisonManager(data_dir=tmp_path, max_stored=None)
    assert [c.describe() for c in again.records()] == [before]
    assert again.artefact(cid, "figure") == png and again.artefact(cid, "csv") == csv
    with pytest.raises(NotReady, match="on disk only"):
        again.get(cid).comparison()
    other = again.submit(base, TWO).id
    assert other != cid  # ids are never reused
    again.delete(cid)
    assert [c.id for c in again.records()] == [other]
    with pytest.raises(KeyError):
        again.artefact(cid, "figure")
    again.close()
    third = ComparisonManager(data_dir=tmp_path, max_stored=None)
    assert [c.id for c in third.records()] == [other]
    assert len(third.runs.records()) == 2  # the deleted comparison's variants went with it
    third.close()


def test_queued_comparisons_resume_and_one_cut_short_is_interrupted(tmp_path, small):
    """Three workers: A's two long variants and B's first (short) one run, then B's second (long);
    B's third and C wait.  A stop interrupts A; B, partly run, cannot be drawn (its queued variant is
    cancelled); C runs in the next manager."""
    short = load_scenario("plane").with_overrides({**small, **SHORT})
    long = load_scenario("plane").with_overrides({**small, **LONG})
    mixed = ComparisonSpec(
        variants=[
            Variant(name="short"),
            Variant(name="long", overrides=LONG),
            Variant(name="long (20)", overrides={**LONG, "control.law": "proportional"}),
        ]
    )
    first = ComparisonManager(data_dir=tmp_path, max_stored=None, max_active=3)
    a, b, c = first.submit(long, TWO).id, first.submit(short, mixed).id, first.submit(short, TWO).id
    wait_for(lambda: first.get(b).runs[1].status == "running", "B's second variant")
    assert [r.status for r in first.get(b).runs] == ["done", "running", "queued"]
    assert first.get(c).status == "running" and {r.status for r in first.get(c).runs} == {"queued"}
    first.close()

    again = ComparisonManager(data_dir=tmp_path, max_stored=None, max_active=3)
    cut = again.get(a).describe()
    assert cut["status"] == "interrupted" and cut["reason"] == INTERRUPTED
    assert [v["status"] for v in cut["variants"]] == ["interrupted", "interrupted"]
    half = again.get(b).describe()
    assert half["status"] == "interrupted" and half["reason"] == INTERRUPTED
    assert [v["status"] for v in half["variants"]] == ["done", "interrupted", "cancelled"]
    with pytest.raises(NotReady):
        again.artefact(b, "figure")
    resumed = ended(again, c)
    assert resumed["status"] == "done" and [v["summary"]["steps"] for v in resumed["variants"]] == [5, 5]
    assert again.artefact(c, "figure").startswith(b"\x89PNG")
    again.close()


def test_comparisons_past_their_age_are_removed_and_said(tmp_path, small, capsys):
    base = load_scenario("plane").with_overrides({**small, **SHORT})
    first = ComparisonManager(data_dir=tmp_path, max_stored=None)
    cid = first.submit(base, TWO).id
    ended(first, cid)
    first.close()
    kept = ComparisonManager(data_dir=tmp_path, max_stored=None, max_age_s=86400.0)
    assert [c.id for c in kept.records()] == [cid]
    kept.close()
    time.sleep(0.05)
    aged = ComparisonManager(data_dir=tmp_path, max_stored=None, max_age_s=0.01)
    assert aged.records() == [] and aged.runs.records() == []
    assert f"removed 1 comparisons whose runs were past their age: {cid}" in capsys.readouterr().err
    aged.close()
