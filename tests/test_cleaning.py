"""clean_track on synthetic raw tables with each quirk of real files, and on the Montana data."""

from pathlib import Path

import numpy as np
import pytest

from graincart.field import TrackError, clean_track, load_track
from graincart.field.readers import RawTable

TRACKS = Path(__file__).resolve().parents[2] / "shared" / "data" / "tracks"
E0, N0 = 640000.0, 5100000.0  # UTM 12N [m]


def raw_table(t, x, y, *, time=True, **columns) -> RawTable:
    """A RawTable in UTM 12N: positions relative to (E0, N0) [m], rows numbered from 1."""
    n = len(x)
    return RawTable(
        source="synthetic.csv",
        x=E0 + np.asarray(x, dtype=float),
        y=N0 + np.asarray(y, dtype=float),
        crs="EPSG:32612",
        rows=np.arange(1, n + 1),
        row_label="line",
        time=np.asarray(t, dtype=float) if time else None,
        columns={k: np.asarray(v) for k, v in columns.items()},
        fields=("x", "y", "time", *columns),
        used={"time": "time"} if time else {},
    )


def straight(n=60, speed=2.0, dt=1.0):
    """Times [s] and northward positions [m] at a constant speed."""
    t = dt * np.arange(n)
    return t, np.zeros(n), speed * t


def assert_accounted(report):
    assert report.n_read == report.n_kept + report.n_removed


def speeds(track):
    same = np.diff(track.columns["part"]) == 0
    return (np.hypot(np.diff(track.x), np.diff(track.y)) / np.diff(track.t))[same]


def test_clean_straight_track_keeps_every_row():
    t, x, y = straight()
    track, report = clean_track(raw_table(t, x, y))
    assert len(track) == 60 and report.removed == {} and track.n_parts == 1
    np.testing.assert_allclose(speeds(track), 2.0)
    assert track.origin == (E0, N0)
    assert "60 lines read, 60 fixes kept" in report.summary()


def test_header_sections_merge_into_one_fix_at_the_header_centre():
    t, _, y = straight(n=30)
    offsets = np.array([-4.5, -1.5, 1.5, 4.5])  # four 3 m sections across the track
    sections = np.tile([1, 2, 3, 4], 30)
    # the last stamp cuts with the two left sections only
    keep = np.ones(120, dtype=bool)
    keep[-2:] = False
    raw = raw_table(
        np.repeat(t, 4)[keep],
        np.tile(offsets, 30)[keep],
        np.repeat(y, 4)[keep],
        flow=np.full(120, 2.5)[keep],
        swath=np.full(120, 3.0)[keep],
        section=sections[keep],
    )
    track, report = clean_track(raw)
    assert len(track) == 30
    np.testing.assert_allclose(track.x, 0.0, atol=1e-9)
    np.testing.assert_allclose(track.columns["flow"][:-1], 10.0)
    assert track.columns["flow"][-1] == pytest.approx(5.0)
    assert track.swath_width_m == pytest.approx(12.0)
    merged = report.removed["merged: several rows (header sections) per time stamp"]
    assert len(merged) == 118 - 30 and 1 not in merged and 2 in merged
    assert_accounted(report)


def test_section_rows_without_a_section_column_merge_by_geometry():
    t, _, y = straight(n=20)
    raw = raw_table(np.repeat(t, 3), np.tile([-3.0, 0.0, 3.0], 20), np.repeat(y, 3))
    track, report = clean_track(raw)
    assert len(track) == 20
    np.testing.assert_allclose(track.x, 0.0, atol=1e-9)
    assert report.counts()["merged: several rows (header sections) per time stamp"] == 40


@pytest.mark.parametrize("interval", [0.8, 1.0])
def test_rounded_time_stamps_are_re_timed_within_the_rounding(interval):
    true_t, x, y = straight(n=200, speed=2.0, dt=interval)
    resolution = 0.864  # stamps rounded to 1e-5 day, as in the 2014 Montana files
    stamps = np.round(true_t / resolution) * resolution
    track, report = clean_track(raw_table(stamps, x, y))
    assert len(track) == 200
    assert np.all(np.diff(track.t) > 0)
    assert np.max(np.abs(track.t - (stamps - stamps[0]))) <= resolution / 2 + 1e-9
    error = (track.t - track.t[0]) - (true_t - true_t[0])
    assert np.std(error) < 0.5 * np.std(stamps - true_t)
    assert np.median(speeds(track)) == pytest.approx(2.0, rel=0.05)
    assert any("rounded to 0.864 s" in note for note in report.notes)


def test_standstill_keeps_first_and_last_fix_of_the_stop():
    t = np.arange(40.0)
    jitter = 0.05 * np.sin(np.arange(20))  # GPS noise while standing [m]
    y = np.r_[2.0 * np.arange(10), 18.0 + jitter, 18.0 + 2.0 * np.arange(1, 11)]
    track, report = clean_track(raw_table(t, np.zeros(40), y))
    (reason,) = [r for r in report.removed if r.startswith("standstill")]
    assert report.removed[reason] == tuple(range(11, 30))  # lines of rows 10..28
    assert len(track) == 21 and track.n_parts == 1
    stop = np.flatnonzero(np.diff(track.t) > 1)
    assert track.t[stop[0] + 1] - track.t[stop[0]] == pytest.approx(20.0)


def test_exact_duplicates_are_dropped_and_named():
    t, x, y = straight(n=10)
    order = np.r_[np.arange(10), 4]
    track, report = clean_track(raw_table(t[order], x[order], y[order]))
    assert len(track) == 10
    assert report.removed == {"exact duplicate of an earlier row": (11,)}


def test_out_of_order_rows_are_sorted_with_a_note():
    t, x, y = straight(n=10)
    order = np.r_[5:10, 0:5]
    track, report = clean_track(raw_table(t[order], x[order], y[order]))
    np.testing.assert_allclose(track.y, y)
    np.testing.assert_array_equal(track.columns["row"][:5], np.arange(6, 11))
    assert any("sorted by time" in note for note in report.notes)


def test_speed_spike_is_removed_and_position_jump_splits_the_track():
    t, x, y = straight(n=80)
    x = x.copy()
    x[20] += 300.0  # one fix 300 m off the track
    x[50:] += 200.0  # the track continues 200 m to the side
    track, report = clean_track(raw_table(t, x, y))
    spike = [r for r in report.removed if r.startswith("outlier: speed")]
    assert report.removed[spike[0]] == (21,)
    assert report.splits == {"position jump (speed above 10 m/s)": 1}
    assert track.n_parts == 2
    assert np.all(speeds(track) < 10.0)
    assert_accounted(report)


def test_heading_spike_is_removed():
    t, x, y = straight(n=30)
    y = y.copy()
    y[15] -= 8.0  # 8 m back and forth within the speed limit
    track, report = clean_track(raw_table(t, x, y))
    (reason,) = [r for r in report.removed if "heading spike" in r]
    assert report.removed[reason] == (16,)
    assert len(track) == 29


def test_logging_gap_splits_the_track_and_trajectory_asks_for_one_part():
    t, x, y = straight(n=40)
    t = np.where(np.arange(40) >= 20, t + 60.0, t)
    track, report = clean_track(raw_table(t, x, y), max_gap_s=10.0)
    assert report.splits == {"logging gap > 10 s": 1}
    assert track.n_parts == 2
    with pytest.raises(TrackError, match="2 parts .* select\\(part=...\\)"):
        track.trajectory()
    second = track.select(part=1)
    assert len(second) == 20 and second.t[0] == pytest.approx(80.0)
    assert second.trajectory().t_end == pytest.approx(track.t[-1])


def test_header_raised_rows_are_flagged_or_dropped():
    t, x, y = straight(n=30)
    harvesting = np.r_[np.ones(10), np.zeros(5), np.ones(15)].astype(int)
    kept, report = clean_track(raw_table(t, x, y, harvesting=harvesting))
    assert len(kept) == 30 and any("header raised kept" in n for n in report.notes)
    dropped, report = clean_track(raw_table(t, x, y, harvesting=harvesting), drop_header_up=True)
    assert report.removed["header raised (drop_header_up=True)"] == tuple(range(11, 16))
    assert report.splits == {"header raised": 1}
    assert dropped.n_parts == 2


def test_missing_time_needs_a_stated_interval_or_speed():
    _, x, y = straight(n=10, speed=1.5)
    raw = raw_table(None, x, y, time=False, distance=np.full(10, 1.5))
    with pytest.raises(TrackError, match="synthetic.csv: it has no time column; pass assume_"):
        clean_track(raw)
    with pytest.raises(TrackError, match="give only one of"):
        clean_track(raw, assume_interval_s=1.0, assume_speed_m_s=2.0)
    by_order, report = clean_track(raw, assume_interval_s=2.0)
    np.testing.assert_allclose(by_order.t, 2.0 * np.arange(10))
    assert any("stated logging interval of 2 s" in note for note in report.notes)
    by_distance, report = clean_track(raw, assume_speed_m_s=3.0)
    np.testing.assert_allclose(by_distance.t, 0.5 * np.arange(10))
    assert any("distance column" in note and "3 m/s" in note for note in report.notes)
    with pytest.raises(TrackError, match="assume_interval_s must be a positive"):
        clean_track(raw, assume_interval_s=-1.0)


def test_stated_time_is_refused_when_the_file_has_time():
    t, x, y = straight(n=10)
    with pytest.raises(TrackError, match="has the time column 'time'; assume_speed_m_s applies"):
        clean_track(raw_table(t, x, y), assume_speed_m_s=2.0)


def test_origin_options():
    t, x, y = straight(n=10)
    centred, _ = clean_track(raw_table(t, x, y), origin="centroid")
    assert centred.origin == pytest.approx((E0, N0 + 9.0))
    assert np.mean(centred.y) == pytest.approx(0.0)
    given, _ = clean_track(raw_table(t, x, y), origin=(E0 - 5.0, N0))
    assert given.x[0] == pytest.approx(5.0)
    with pytest.raises(TrackError, match="origin must be 'first', 'centroid' or a finite"):
        clean_track(raw_table(t, x, y), origin="middle")


def test_bad_parameters_and_nothing_left():
    t, x, y = straight(n=10)
    with pytest.raises(TrackError, match="max_speed_m_s must be a positive finite number"):
        clean_track(raw_table(t, x, y), max_speed_m_s=-1.0)
    with pytest.raises(TrackError, match="1 fix\\(es\\) left after cleaning"):
        clean_track(raw_table([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]))


def test_summary_lists_every_reason_with_counts_and_rows():
    t, x, y = straight(n=40)
    x = x.copy()
    x[7] += 400.0
    order = np.r_[np.arange(40), 30]
    _, report = clean_track(raw_table(t[order], x[order], y[order]))
    text = report.summary()
    assert "removed 1: exact duplicate of an earlier row (lines 41)" in text
    assert "removed 1: outlier: speed above 10 m/s, then back on track (lines 8)" in text
    assert_accounted(report)


# --------------------------------------------------------------------------- real files


def load(name):
    path = TRACKS / name
    if not path.is_file():
        pytest.skip(f"../shared/data not found: {path}")
    return load_track(path)


@pytest.fixture(scope="module")
def montana_2014():
    return load("FarmerB_YE_YLD_2014_sec1west.zip")


@pytest.mark.shared_data
def test_montana_2014_cleans_to_plausible_combine_motion(montana_2014):
    track, report = montana_2014, montana_2014.report
    assert 40000 < len(track) <= 47872
    assert report.n_read == 47872
    assert_accounted(report)
    v = speeds(track)
    assert 1.0 < np.median(v) < 3.0
    assert np.max(v) <= 10.0
    assert 300 < np.ptp(track.x) < 3000 and 300 < np.ptp(track.y) < 3000
    assert report.counts()["outlier: speed above 10 m/s, then back on track"] > 100
    assert any("rounded" in note for note in report.notes)
    assert track.swath_width_m == pytest.approx(12.192)


@pytest.mark.shared_data
def test_john_deere_export_merges_eight_section_rows_per_stamp():
    track = load("FarmerB_JDexport_2019_sec1west_wheat_HRW.zip")
    report = track.report
    merged = report.counts()["merged: several rows (header sections) per time stamp"]
    assert merged > 10000
    assert len(track) == np.unique(track.t).size
    assert len(track) + merged <= 18400
    assert_accounted(report)
    v = speeds(track)
    assert 1.0 < np.median(v) < 3.0 and np.max(v) < 5.0
    assert 100 < np.ptp(track.x) < 1000 and 100 < np.ptp(track.y) < 1000
    assert track.swath_width_m == pytest.approx(8 * 5 * 0.3048)
    assert np.isfinite(track.columns["heading"]).all()
