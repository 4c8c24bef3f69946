"""POST /runs/batch: a list or a sweep, expanded the same way each time, validated whole before
anything is queued; and the record limit refuses a batch that would pass it."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.batch import MAX_BATCH, BatchRequest, expand


def sweep(**fields) -> BatchRequest:
    return BatchRequest.model_validate({"sweep": {"scenario": "plane", **fields}})


def test_a_grid_is_every_combination_in_the_order_given():
    runs = expand(
        sweep(
            overrides={"stop.max_steps": 9}, grid={"control.lam": [0.1, 0.2], "assumed.au": [500, 600, 700]}
        )
    )
    assert [(r.overrides["control.lam"], r.overrides["assumed.au"]) for r in runs] == [
        (0.1, 500),
        (0.1, 600),
        (0.1, 700),
        (0.2, 500),
        (0.2, 600),
        (0.2, 700),
    ]
    assert all(r.scenario == "plane" and r.overrides["stop.max_steps"] == 9 for r in runs)


def test_random_samples_lie_in_their_ranges_and_a_seed_makes_the_same_runs():
    req = {
        "grid": {"control.lam": [0.1, 0.2]},
        "random": {
            "assumed.au": {"low": 400, "high": 800},
            "world.seed": {"low": 0, "high": 3, "integer": True},
        },
        "n": 50,
    }
    a, b = expand(sweep(**req, seed=7)), expand(sweep(**req, seed=7))
    other = expand(sweep(**req, seed=8))
    assert len(a) == 100 and [r.overrides for r in a] == [r.overrides for r in b]
    assert [r.overrides for r in a] != [r.overrides for r in other]
    au = [r.overrides["assumed.au"] for r in a]
    seeds = {r.overrides["world.seed"] for r in a}
    assert all(400 <= x < 800 for x in au) and max(au) - min(au) > 200
    assert seeds == {0, 1, 2, 3} and all(isinstance(r.overrides["world.seed"], int) for r in a)
    assert [r.overrides["control.lam"] for r in a] == [0.1] * 50 + [0.2] * 50


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ({}, "exactly one of runs"),
        ({"runs": [{}], "sweep": {}}, "exactly one of runs"),
        ({"runs": []}, "at least 1"),
        ({"sweep": {"n": 3}}, "n > 1 repeats the same run"),
        (
            {"sweep": {"grid": {"control.lam": [0.1]}, "random": {"control.lam": {"low": 0, "high": 1}}}},
            "both grid and random",
        ),
        ({"sweep": {"random": {"world.seed": {"low": 0.5, "high": 3, "integer": True}}}}, "whole bounds"),
        ({"sweep": {"random": {"assumed.au": {"low": 9, "high": 3}}}}, "must not exceed"),
        ({"sweep": {"grid": {"control.lam": []}}}, "at least 1"),
    ],
)
def test_a_malformed_batch_is_refused_naming_why(body, says):
    with pytest.raises(ValidationError, match=says):
        BatchRequest.model_validate(body)


def test_batches_over_rest_are_validated_whole_and_queued_in_order(api, small):
    """The shared demo keeps 2 records in memory and steps 1 run at a time."""
    too_big = {"sweep": {"grid": {"control.lam": [0.1] * 40, "assumed.au": [500.0] * 30}}}
    r = api.post("/runs/batch", json=too_big)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "sweep"]
    assert f"at most {MAX_BATCH}" in r.json()["detail"][0]["msg"]
    bad_third = {"runs": [{"overrides": small}, {"overrides": small}, {"overrides": {"no.such.key": 1}}]}
    r = api.post("/runs/batch", json=bad_third)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "runs", 2, "overrides"]
    assert "no.such.key" in r.json()["detail"][0]["msg"]
    r = api.post("/runs/batch", json={"sweep": {"overrides": small, "grid": {"stop.max_steps": [2, 3, 4]}}})
    assert r.status_code == 409 and "3 more asked (limit 2" in r.json()["detail"]
    assert api.get("/runs").json() == []  # nothing of a refused batch was queued
    r = api.post("/runs/batch", json={"sweep": {"overrides": small, "grid": {"stop.max_steps": [3, 2]}}})
    assert r.status_code == 202, r.text
    bid, ids = r.json()["batch"], r.json()["ids"]
    listed = api.get("/runs", params={"batch": bid}).json()
    assert [x["id"] for x in listed] == ids and [x["max_steps"] for x in listed] == [3, 2]
    assert all(x["batch"] == bid for x in listed)
    for run_id in ids:
        assert api.delete(f"/runs/{run_id}").status_code == 204
