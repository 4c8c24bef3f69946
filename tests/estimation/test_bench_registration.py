"""``dvs bench registration`` on the plane family: every row printed, ESM registers the pair."""

from __future__ import annotations

from dvs_core.bench import registration


def test_plane_family_prints_ecc_single_and_pyramid_rows_and_esm_succeeds(capsys):
    assert registration.main(["--trials", "1", "--family", "plane-small"]) == 0
    out = capsys.readouterr().out
    assert "cores" in out.splitlines()[0]
    lines = out.splitlines()
    rows = {line[14:42].strip(): line.split() for line in lines if line.startswith("plane-small ")}
    assert set(rows) == {
        "ECC homography",
        "ECC homography, 4 levels",
        "ESM 10 par (30k px)",
        "ESM full (parallax+surface)",
        "ESM full, own initialise",
    }
    for name in ("ESM 10 par (30k px)", "ESM full, own initialise"):
        err, success = float(rows[name][-2]), rows[name][-1]
        assert success == "100%" and err < 0.02, (name, rows[name])
    paired = [line for line in lines if line.startswith("plane-small: on the")]
    assert paired and all("ESM 10 par (30k px)" in line for line in paired)
