"""Clear-sky solar from the site and date (``solar.model = "clearsky"``), checked against pvlib."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pvlib
import pytest

from uav_twin.cli import main
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.scenario import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:pvlib")  # pvlib's own pandas calls
SITE = {"solar.model": "clearsky"}


def _scenario(date: str):
    return load_scenario(None).override(**SITE, **{"site.date": date})


def test_clearsky_irradiance_is_pvlibs_at_the_site():
    s = _scenario("2026-06-21")
    site = s.site
    loc = pvlib.location.Location(
        site.origin_lat, site.origin_lon, tz=site.timezone, altitude=site.origin_alt + s.levels.charge
    )
    for hour in (7.0, 10.5, 13.25, 18.0):
        t = pd.DatetimeIndex([pd.Timestamp("2026-06-21", tz=site.timezone) + pd.Timedelta(hours=hour)])
        ref = float(loc.get_clearsky(t, model="ineichen")["ghi"].iloc[0])
        assert float(physics.irradiance(s, hour)) == pytest.approx(ref, rel=1e-6, abs=1e-6)


def test_the_papers_site_keeps_its_own_time_and_clearsky_peaks_at_local_solar_noon():
    """Oxford, Ohio is on America/New_York: the plan's hours are local hours, so the clear-sky
    harvest peaks in the hour of local solar noon (13:41 EDT on 21 June at 84.75 deg W), and a site
    moved elsewhere with its own zone peaks at its own solar noon too."""
    s = _scenario("2026-06-21")
    assert load_scenario(None).site.timezone == "America/New_York"
    t = np.linspace(0.0, 24.0, 24 * 60 + 1)
    noon = float(t[np.argmax(physics.harvest_power(s, t))])
    assert 13.55 < noon < 13.85, noon
    zurich = s.override(
        **{"site.origin_lat": 47.37, "site.origin_lon": 8.55, "site.timezone": "Europe/Zurich"}
    )
    noon_zh = float(t[np.argmax(physics.harvest_power(zurich, t))])
    assert 13.3 < noon_zh < 13.6, noon_zh  # 12:00 + (15 - 8.55) deg x 4 min + DST, less 2 min of EoT
    served = np.asarray(s.users.per_hour, float)
    assert served[:5].sum() == 0 and served[9:17].min() > 0  # the users' day is the site's daytime


def test_june_noon_beats_december_noon_and_nights_are_dark():
    june, dec = _scenario("2026-06-21"), _scenario("2026-12-21")
    assert physics.irradiance(june, 13.0) > 1.5 * physics.irradiance(dec, 13.0) > 0.0
    for s in (june, dec):
        assert physics.irradiance(s, 2.0) == 0.0 and physics.harvest_power(s, 23.5) == 0.0
    day = lambda s: float(physics.harvest_energy(s, 0.0, 24.0))  # noqa: E731
    assert day(june) > 2.0 * day(dec)


def test_harvest_energy_is_the_integral_of_harvest_power():
    s = _scenario("2026-03-15")
    t = np.linspace(6.0, 9.5, 20001)
    p = physics.harvest_power(s, t)
    riemann = float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))
    assert float(physics.harvest_energy(s, 6.0, 9.5)) == pytest.approx(riemann, rel=1e-5)
    t_on, _ = physics.charge_window(s, physics.hover_power(s), 12)
    if np.isfinite(t_on):
        assert (
            physics.harvest_power(s, t_on + 0.01)
            > physics.hover_power(s)
            > physics.harvest_power(s, t_on - 0.01)
        )


def test_clearsky_reaches_the_planners_through_physics():
    s = _scenario("2026-06-21")
    tab = physics.transition_table(s)
    assert tab.harvest_wh[13, 2, 2] > tab.harvest_wh[9, 2, 2] > 0.0 == tab.harvest_wh[2, 2, 2]
    paper = physics.transition_table(load_scenario(None))
    assert tab.harvest_wh[:, 2, 2].sum() < paper.harvest_wh[:, 2, 2].sum()  # Eq. 4 peaks at 2000 W/m^2


@pytest.mark.parametrize(
    "text, words",
    [
        ('[solar]\nmodel = "sunny"\n', "solar.model: expected 'paper' or 'clearsky'"),
        ('[site]\ntimezone = "Mars/Olympus"\n', "site.timezone: unknown time zone 'Mars/Olympus'"),
        ("[site]\norigin_lat = 47.4\norigin_lon = 8.5\n", "site.timezone: the site is moved"),
    ],
)
def test_bad_solar_input_is_one_line(tmp_path, capsys, text, words):
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=words.split(":")[0]):
        load_scenario(f)
    assert main(["plan", "--policy", "greedy", "--scenario", str(f), "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and not (tmp_path / "p.json").exists()
