import pytest

from dvs_core.bench import loop as loop_bench


@pytest.mark.slow
def test_loop_bench_runs_previous_and_new_on_the_same_trajectory(capsys):
    assert loop_bench.main(["--size", "320x240", "--steps", "6"]) == 0
    out = capsys.readouterr().out.splitlines()
    cells = [r.strip("|").split("|") for r in out if r.startswith("| ")]
    rows = {c[0].strip(): c[1:] for c in cells}
    for stage in ("render", "registration", "loop", "render, CPU time of both threads"):
        previous, now = (float(v) for v in rows[stage])
        assert previous > 0 and now > 0
    previous, now = (v.strip() for v in rows["final error"])
    assert previous == now and "mm" in now  # bit-identical images: the same run
    assert any(line.startswith("loop rate now") for line in out)


def test_loop_bench_rejects_too_few_steps():
    with pytest.raises(SystemExit):
        loop_bench.main(["--steps", "1"])
