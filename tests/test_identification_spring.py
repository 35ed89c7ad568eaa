"""The cable spring's fit (identification/spring_fit.py) on force triangles of the plant.

The plant's a and b are 20 % off the data sheet and the Bowden encoder has an unknown
zero; the fit must find a and b within 5 % and the same offset in both knee poses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from identification.errors import IdentificationError
from identification.identify import Identification, identify_session
from identification.spring_fit import hysteresis
from recordings.session_reader import read_session
from tests import identification_sim as sim


@pytest.fixture(scope="module", params=[False, True], ids=["clean", "noisy"])
def spring_identified(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Identification:
    path = tmp_path_factory.mktemp("spring") / "spring.mcap"
    sim.session_file(path, sim.cable_spring, noisy=request.param)
    return identify_session(read_session(path))


def test_the_quadratic_spring_is_recovered(spring_identified: Identification) -> None:
    fit = spring_identified.cable
    assert fit is not None
    true = sim.true_params().bowden
    assert fit.a_N_per_m2 == pytest.approx(true.stiffness_quadratic_N_per_m2, rel=0.05)
    assert fit.b_N_per_m == pytest.approx(true.stiffness_linear_N_per_m, rel=0.05)
    assert 0.0 < fit.a_se < 0.05 * fit.a_N_per_m2
    assert 0.0 < fit.b_se < 0.05 * fit.b_N_per_m
    assert fit.nrmse < 0.02
    # both knee poses, the encoder's zero found in each
    assert fit.data.parts == (1, 2)
    offset = true.gear_ratio_m_per_rad * sim.ENCODER_OFFSET_rad
    assert fit.offsets_m == pytest.approx((offset, offset), abs=1e-4)
    assert spring_identified.ankle is None
    assert spring_identified.experiments == ("cable-spring",)


def test_the_simulated_cable_has_no_hysteresis(spring_identified: Identification) -> None:
    fit = spring_identified.cable
    assert fit is not None
    assert fit.hysteresis is not None
    assert abs(fit.hysteresis.mean_gap_N) < 1.0
    assert all(h is not None and abs(h.mean_gap_N) < 1.0 for h in fit.part_hysteresis)
    assert set(np.unique(fit.data.direction)) <= {-1, 0, 1}
    assert np.sum(fit.data.direction > 0) > 1000
    assert np.sum(fit.data.direction < 0) > 1000


def test_hysteresis_is_loading_above_unloading() -> None:
    dx = np.tile(np.linspace(0.0, 0.03, 500), 2)
    direction = np.repeat(np.array([1, -1], dtype=np.int64), 500)
    residual = np.where(direction > 0, 4.0, -4.0) + np.where(dx > 0.02, 2.0 * direction, 0.0)
    h = hysteresis(dx, residual, direction)
    assert h is not None
    assert h.mean_gap_N == pytest.approx(8.0 + 4.0 * np.mean(dx[:500] > 0.02))
    assert h.max_gap_N == pytest.approx(12.0)
    assert hysteresis(dx, residual, np.ones(1000, dtype=np.int64)) is None


def test_triangles_too_low_are_an_error(tmp_path: Path) -> None:
    path = tmp_path / "low.mcap"
    sim.session_file(path, lambda run: sim.cable_spring(run, peak_N=40.0))
    with pytest.raises(IdentificationError, match="cable-spring: the cable force reached only"):
        identify_session(read_session(path))


def test_a_slack_cable_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "slack.mcap"
    sim.session_file(path, lambda run: sim.cable_spring(run, peak_N=4.0))
    with pytest.raises(IdentificationError, match="cable-spring: part 1 has 0 taut samples"):
        identify_session(read_session(path))
