"""The filter contract (magopt.testing.check_filter) on every filter, the way check_planner runs on every planner."""

from __future__ import annotations

import numpy as np
import pytest

import magopt as mo
from magopt.estimation.filtering import Filter, FilterEvent
from magopt.estimation.grid_filter import GridFilter
from magopt.estimation.particle_filter import ParticleFilter
from magopt.testing import check_filter

FACTORIES = {
    "particle": lambda m, v, s: ParticleFilter(m, v, n=1000, sigma=100.0, rng=s),
    "particle-resample-always": lambda m, v, s: ParticleFilter(m, v, n=500, sigma=100.0, rng=s, resample_threshold=1.0),
    "grid": lambda m, v, s: GridFilter(m, v, sigma=100.0, rng=s),
    "grid-heading-layers": lambda m, v, s: GridFilter(m, v, sigma=100.0, heading_bins=36, rng=s),
}


@pytest.mark.parametrize("make", FACTORIES.values(), ids=FACTORIES.keys())
def test_check_filter(make) -> None:
    report = check_filter(make)
    assert report.ok, report.failures
    assert {r.name for r in report.results} >= {"protocol", "bad_input", "degenerate", "reproducible"}


@pytest.mark.parametrize("make", [FACTORIES["particle"], FACTORIES["grid"]], ids=["particle", "grid"])
def test_check_filter_on_the_lab_map(make) -> None:
    check_filter(make, mo.maps.builtin("lab"), seed=3, raise_on_failure=True)


def test_check_filter_catches_a_bad_filter() -> None:
    class Degrees(ParticleFilter):
        """Takes the yaw rate in degrees per second (a units bug) and forgets to count recoveries."""

        def predict(self, omega: float, speed: float | None = None) -> None:
            super().predict(float(np.rad2deg(omega)), speed)

    report = check_filter(lambda m, v, s: Degrees(m, v, n=500, sigma=100.0, rng=s))
    assert not report.ok
    assert any("rad" in r.message for r in report.failures)
    with pytest.raises(mo.errors.MagoptError, match="contract"):
        report.raise_if_failed()


def test_both_filters_share_one_event_vocabulary() -> None:
    lab = mo.maps.builtin("lab")
    for f in (ParticleFilter(lab, mo.Unicycle(), n=50), GridFilter(lab, mo.Unicycle())):
        f.initialize([0.0, 1.0, 0.0])
        assert isinstance(f, Filter)  # (after initialize: the protocol's properties raise before)
        assert set(f.events.as_dict()) == {"resampled", "degenerate", "recovered", "uniform_fills",
                                           "dropped_readings", "truncations"}  # fmt: skip
        assert f.last_event is FilterEvent.NONE
    assert FilterEvent.NONE < FilterEvent.RESAMPLED < FilterEvent.TRUNCATED < FilterEvent.RECOVERED
