"""Telemetry rows: every name must be a field (a mistyped key is an error, not a silent NaN column)."""

from __future__ import annotations

import numpy as np
import pytest

from dvs_core.sim.telemetry import FIELDS, Telemetry


def test_a_mistyped_field_is_an_error_and_nothing_is_appended():
    tel = Telemetry()
    with pytest.raises(ValueError, match=r"unknown telemetry field\(s\) 'rms_flor'.*rms_floor"):
        tel.append(t=0.0, rms=3.5, rms_flor=1.0)
    assert len(tel) == 0


def test_a_row_keeps_its_values_and_fields_not_given_are_nan():
    tel = Telemetry()
    tel.append(t=0.5, eps=np.arange(6.0), rms=3.5)
    a = tel.arrays()
    assert a["t"].tolist() == [0.5] and a["rms"].tolist() == [3.5]
    assert a["eps"].tolist() == [[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]]
    assert np.isnan(a["twist"]).all() and a["twist"].shape == (1, FIELDS["twist"])
    with pytest.raises(ValueError, match="'eps' needs 6 values, got 3"):
        tel.append(eps=[1.0, 2.0, 3.0])
