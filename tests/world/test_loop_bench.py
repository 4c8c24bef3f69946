import pytest

from dvs_core.bench import loop as loop_bench


@pytest.mark.slow
def test_loop_bench_runs_previous_and_new_on_the_same_task(capsys):
    assert loop_bench.main(["--size", "320x240", "--steps", "6"]) == 0
    out = capsys.readouterr().out.splitlines()
    cells = [r.strip("|").split("|") for r in out if r.startswith("| ")]
    rows = {c[0].strip(): c[1:] for c in cells}
    for stage in ("render", "registration", "loop", "render, CPU time of both threads"):
        previous, now = (float(v) for v in rows[stage])
        assert previous > 0 and now > 0
    previous, now = (v.strip() for v in rows["final error"])
    pairs = (v.split(",") for v in (previous, now))
    (mm_then, deg_then), (mm_now, deg_now) = ((float(a.split()[0]), float(b.strip(" °"))) for a, b in pairs)
    # the same noiseless images, other noise streams (σ = 0.5): the same path to within the noise
    assert abs(mm_now - mm_then) < 0.01 * mm_then and abs(deg_now - deg_then) < 0.01 * deg_then
    assert any(line.startswith("loop rate now") for line in out)


def test_loop_bench_rejects_too_few_steps():
    with pytest.raises(SystemExit):
        loop_bench.main(["--steps", "1"])
