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
                                           "dropped_readings", "truncations", "off_map"}  # fmt: skip
        assert f.last_event is FilterEvent.NONE
    order = [FilterEvent.NONE, FilterEvent.OFF_MAP, FilterEvent.RESAMPLED, FilterEvent.TRUNCATED, FilterEvent.RECOVERED]
    assert order == sorted(order)


def _masked_map_with_std() -> mo.MagneticMap:
    """The contract's test map with a masked corner (an unsurveyed room) and a standard-error grid."""
    from magopt.testing import test_map

    m = test_map()
    X, Y = np.meshgrid(m.x, m.y)
    valid = ~((X > 1.5) & (Y > 1.0))
    std = 20.0 + 10.0 * np.abs(X)
    return mo.MagneticMap.from_grid(m.x, m.y, m.values, mask=valid, std=std)


OPTION_FACTORIES = {
    "particle-map-std": lambda m, v, s: ParticleFilter(m, v, n=1000, sigma=100.0, rng=s, map_std=True),
    "particle-impossible": lambda m, v, s: ParticleFilter(m, v, n=1000, sigma=100.0, rng=s, off_map="impossible"),
    "grid-map-std": lambda m, v, s: GridFilter(m, v, sigma=100.0, rng=s, map_std=True),
    "grid-impossible": lambda m, v, s: GridFilter(m, v, sigma=100.0, rng=s, off_map="impossible"),
}


@pytest.mark.parametrize("make", OPTION_FACTORIES.values(), ids=OPTION_FACTORIES.keys())
def test_check_filter_with_map_error_and_a_masked_room(make) -> None:
    check_filter(make, _masked_map_with_std(), seed=1, raise_on_failure=True)
