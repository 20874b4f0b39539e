"""Yield maps: real files agree with the monitors' own bu/ac, procedural maps, bad files."""

import numpy as np
import pytest
from shapely.geometry import LineString
from test_boundaries import SHARED

from graincart.field.boundaries import default_field, load_field
from graincart.field.readers import read_raw
from graincart.field.yieldmap import (
    CHUNK,
    KG_M2_PER_T_HA,
    YieldError,
    procedural_yield,
    yield_from_file,
)

TRACKS = SHARED / "tracks"
FIELDS = SHARED / "fields"
WHEAT_BUSHEL_KG = 27.2155  # 60 lb
BARLEY_BUSHEL_KG = 21.7724  # 48 lb
PAIRS = [
    ("FarmerB_YE_YLD_2014_sec1west.zip", "sec1west_bbox.zip", {}, WHEAT_BUSHEL_KG),
    ("FarmerB_JDexport_2019_sec1west_wheat_HRW.zip", "sec1west_bbox.zip", {}, WHEAT_BUSHEL_KG),
    ("FarmerB_YE_YLD_2015_sec1east.zip", "sec1east_bbox.zip", {}, BARLEY_BUSHEL_KG),
    ("FarmerI_YE_YLD_2016_henrys.zip", "henrys_bbox.zip", {"interval_s": 1.0}, WHEAT_BUSHEL_KG),
]


def need(path):
    if not path.is_file():
        pytest.skip(f"../shared/data not found: {path}")
    return path


@pytest.mark.shared_data
@pytest.mark.parametrize(("track", "boundary", "kwargs", "bushel"), PAIRS)
def test_real_yield_matches_the_monitors_bushels(track, boundary, kwargs, bushel):
    field = load_field(need(FIELDS / boundary))
    ymap = yield_from_file(need(TRACKS / track), field, **kwargs)
    # The monitor's own volumetric yield, converted with the crop's bushel weight, agrees
    # with the mass-flow yield (medians within 25 %: moisture and the monitors' filters).
    raw = read_raw(TRACKS / track)
    logged = np.median(raw.columns["yield_bu_ac"]) * bushel / 4046.8564224
    assert np.median(ymap.values) == pytest.approx(logged, rel=0.25)
    # Interpolation: at a fix the map is the average of the fixes near it, between their
    # extremes, and it is positive everywhere in the field.
    inside = ymap.at(ymap.xy[:50])
    assert np.all(inside > 0) and np.all(inside <= ymap.values.max())
    minx, miny, maxx, maxy = field.polygon.bounds
    grid = np.column_stack([np.linspace(minx, maxx, 40), np.linspace(miny, maxy, 40)])
    assert np.all(ymap.at(grid) > 0)


@pytest.mark.shared_data
def test_a_yield_file_of_another_field_is_refused():
    field = load_field(need(FIELDS / "henrys_bbox.zip"))
    with pytest.raises(YieldError, match="does not overlap") as info:
        yield_from_file(need(TRACKS / "FarmerB_YE_YLD_2015_sec1east.zip"), field)
    assert "\n" not in str(info.value)


@pytest.mark.shared_data
def test_flow_without_time_needs_the_interval():
    field = load_field(need(FIELDS / "henrys_bbox.zip"))
    with pytest.raises(YieldError, match="pass interval_s"):
        yield_from_file(need(TRACKS / "FarmerI_YE_YLD_2016_henrys.zip"), field)


def test_procedural_yield_is_deterministic_with_the_asked_mean():
    field = default_field()
    a, b = procedural_yield(field, seed=3), procedural_yield(field, seed=3)
    other = procedural_yield(field, seed=4)
    rng = np.random.default_rng(0)
    minx, miny, maxx, maxy = field.polygon.bounds
    pts = np.column_stack([rng.uniform(minx, maxx, 4000), rng.uniform(miny, maxy, 4000)])
    values = a.at(pts)
    assert np.array_equal(values, b.at(pts)) and not np.array_equal(values, other.at(pts))
    assert np.all(np.abs(values / (8.0 * KG_M2_PER_T_HA) - 1.0) <= 0.2 + 1e-12)
    assert np.mean(values) == pytest.approx(0.8, rel=0.1)
    assert np.std(values) > 0.01
    assert a.t_ha(pts[:1])[0] == pytest.approx(values[0] * 10.0)


def test_a_whole_crop_grid_of_points_gets_each_point_s_own_yield():
    # More points than one chunk (a field's crop grid): the same values as point by point.
    field = default_field()
    rng = np.random.default_rng(1)
    minx, miny, maxx, maxy = field.polygon.bounds
    n = 2 * CHUNK + 7
    pts = np.column_stack([rng.uniform(minx, maxx, n), rng.uniform(miny, maxy, n)])
    fixes = procedural_yield(field, seed=2)
    logged = type(fixes)("fixes", pts[::50], fixes.at(pts[::50]), 0.8)  # a "file" of fixes
    for yield_map in (fixes, logged):
        values = yield_map.at(pts)
        some = rng.integers(0, n, 40)
        assert values.shape == (n,)
        assert np.array_equal(values[some], [yield_map.at(pts[k])[0] for k in some])


def test_mass_along_a_swath_is_yield_times_area():
    field = default_field()
    flat = procedural_yield(field, mean_t_ha=5.0, variation=0.0)
    line = LineString([(50, 50), (350, 50)])
    mass = flat.mass_along(line, width=9.14)
    assert mass[0] == 0.0 and np.all(np.diff(mass) > 0)
    assert mass[-1] == pytest.approx(0.5 * 9.14 * 300.0)


def test_route_mass_is_flat_yield_times_cut_area():
    from graincart.field.coverage import plan_harvest

    field = default_field()
    route = plan_harvest(field, 2).routes[1]
    flat = procedural_yield(field, mean_t_ha=6.0, variation=0.0)
    s, kg = flat.route_mass(route)
    cut = sum(seg.length for seg in route.segments if seg.harvesting)
    assert kg[-1] == pytest.approx(0.6 * route.swath_width * cut, rel=1e-9)
    assert s[-1] == pytest.approx(route.length) and np.all(np.diff(kg) >= 0)
    assert np.all(np.diff(s) >= -1e-9)
    # No grain on turns: the mass does not change across a turn.
    k = next(i for i, seg in enumerate(route.segments) if seg.kind == "turn")
    a, b = np.interp([route.starts[k] + 1e-6, route.starts[k + 1] - 1e-6], s, kg)
    assert b == pytest.approx(a, abs=1e-6)


def test_bad_procedural_parameters_and_fields_without_crs(tmp_path):
    with pytest.raises(YieldError, match="variation must be in"):
        procedural_yield(default_field(), variation=1.5)
    csv = tmp_path / "y.csv"
    csv.write_text("Longitude,Latitude,Yield_kg_ha\n-110,47,5000\n-110.001,47,5100\n")
    with pytest.raises(YieldError, match="has no CRS"):
        yield_from_file(csv, default_field())
