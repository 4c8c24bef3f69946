"""The engine's command queue on a real Engine and Simulation (320×240): bounded,
repeats merged, a command that times out is dropped and never applied, due steps run first, hz is live;
the estimator's warm-up at start is announced, and the commands sent during it are held and applied."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from app.engine import WARM_UP, CommandTimeout, Engine, QueueFull
from app.live_api import state_of
from app.viewer import status_line
from dvs_core.scenarios import load_scenario


@pytest.fixture()
def engine(small) -> Iterator[Engine]:
    eng = Engine(load_scenario("plane").with_overrides(small), rate=0, defaults=small, max_queue=3)
    eng.start()
    eng.wait(lambda s: not s.notice, timeout=300)  # warmed up (a fresh clone compiles the kernels)
    yield eng
    eng.close()


def test_repeated_updates_merge_and_the_queue_is_bounded(engine):
    with engine.held():  # the engine stands still: every command below queues behind it
        updates = [engine.submit("update", {"control.lam": 1.0 + i}) for i in range(20)]
        steps = [engine.submit(kind) for kind in ("step", "pause", "reset")]  # 4 pending groups
        with pytest.raises(QueueFull):  # max_queue = 3 groups: the reset was one too many
            steps[-1].result(0)
        assert not any(f.done() for f in updates + steps[:2])
    snaps = [f.result(30) for f in updates]
    assert len({s.version for s in snaps}) == 1  # one merged update answered all 20
    assert snaps[0].scenario.control.lam == 20.0  # the last one wins, as if applied in turn
    assert steps[0].result(30).k == 1 and steps[1].result(30).playing is False


def test_a_command_that_times_out_is_dropped_not_applied_later(engine):
    with engine.held():  # not taken within its timeout, by construction
        with pytest.raises(CommandTimeout, match="dropped"):
            engine.call("update", {"control.lam": 42.0}, timeout=0.05)
    engine.call("pause")  # drains the queue
    assert engine.snapshot.scenario.control.lam != 42.0


def test_held_holds_the_steps_and_the_commands(engine):
    """No step runs and no command is taken inside a held() block, even while playing."""
    engine.call("start")
    with engine.held():
        k = engine.snapshot.k
        step = engine.submit("step")
        time.sleep(0.2)  # however long the block lasts, held means nothing moves
        assert engine.snapshot.k == k and not step.done()  # playing, yet held: no step, no command
    assert step.result(60).k > k  # released: the step is taken, and the run goes on
    engine.call("pause")


def test_a_flood_of_updates_does_not_starve_the_loop(engine):
    """Flat out (rate 0) a step is always due: steps and command groups must alternate.  The flood
    lasts a number of update groups, not a time window, so the run cannot reach its budget on any
    machine (a group costs at least one step)."""
    engine.call("update", {"stop.tol_v": 1e-12, "stop.tol_w": 1e-12})  # the run must not end meanwhile
    engine.call("start")
    engine.wait(lambda s: s.k >= 3, timeout=60)
    stop = threading.Event()
    versions: set[int] = set()  # one per update group the engine ran (merged requests share it)
    groups = 40  # well inside the scenario's 600-step budget

    def flood(lam: float) -> None:
        while not stop.is_set():
            versions.add(engine.call("update", {"control.lam": lam}).version)
            if len(versions) >= groups:
                stop.set()

    threads = [threading.Thread(target=flood, args=(lam,)) for lam in (9.0, 11.0)]
    k0 = engine.snapshot.k
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    stop.set()
    steps = engine.snapshot.k - k0
    assert engine.snapshot.phase == "running", engine.snapshot.reason
    print(f"\nflood: {len(versions)} update groups and {steps} steps")
    assert len(versions) > 10 and steps >= len(versions) - 2  # the bug: ~0 steps among the commands
    snap = engine.snapshot  # hz is measured from the time since the last step: a stall reads as slow
    assert snap.rate(snap.stepped_at + 10.0) == pytest.approx(0.1) and snap.rate() > 0
    engine.call("pause")
    assert engine.snapshot.rate() == 0.0


def test_commands_sent_while_the_estimator_warms_up_are_held_then_applied(small):
    """From its construction until its thread has warmed the estimator up, the engine's snapshots carry
    WARM_UP, which GET /state and the view's status line show instead of "ready"; commands sent
    meanwhile wait for the warm-up (their timeout runs from its end), then are applied in order."""
    eng = Engine(load_scenario("plane").with_overrides(small), rate=0, defaults=small)
    try:
        warming = eng.snapshot
        assert warming.notice == WARM_UP and state_of(warming).notice == WARM_UP
        assert f"<b>{WARM_UP}</b> · step 0" in status_line(warming)
        assert "<b>ready</b>" not in status_line(warming)
        eng.start()
        # most likely sent during the warm-up, but the test holds whether or not it has ended
        held = eng.submit("update", {"control.lam": 4.25})
        applied = eng.call("update", {"control.gamma": 3.5})  # its timeout runs from the warm-up's end
        assert held.done()  # queued before it, so answered no later
        first, control = held.result(), applied.scenario.control
        assert first.notice == "" and first.scenario.control.lam == 4.25
        assert applied.notice == "" and (control.lam, control.gamma) == (4.25, 3.5)
        assert first.version > warming.version and first.run == warming.run  # live changes: no reset
        stepped = eng.call("step")
        assert (stepped.k, stepped.phase, state_of(stepped).notice) == (1, "running", "")
        assert "<b>running</b> · step 1" in status_line(stepped)
    finally:
        eng.close()
