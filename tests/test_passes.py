"""Pass/turn segmentation, Track.select, Track.trajectory and Track's own checks."""

import math
from pathlib import Path

import numpy as np
import pytest

from graincart.field import Segment, Track, TrackError, Trajectory, load_track, segment_passes

TRACKS = Path(__file__).resolve().parents[2] / "shared" / "data" / "tracks"


def serpentine(n_passes=4, length=200.0, spacing=12.0, speed=2.0, dt=1.0):
    """Back-and-forth passes joined by half-circle headland turns (a combine's boustrophedon).

    Returns t [s], x, y [m] and the pass number of each fix.
    """
    radius = spacing / 2
    xs, ys, numbers = [], [], []
    step = speed * dt
    for k in range(n_passes):
        along = np.arange(0.0, length, step)
        ys.append(along if k % 2 == 0 else length - along)
        xs.append(np.full(along.size, k * spacing))
        numbers.append(np.full(along.size, k + 1))
        if k < n_passes - 1:
            angle = np.arange(step / radius, math.pi, step / radius)
            centre = k * spacing + radius
            top = k % 2 == 0
            xs.append(centre - radius * np.cos(angle))
            ys.append(length + radius * np.sin(angle) if top else -radius * np.sin(angle))
            numbers.append(np.full(angle.size, k + 1))
    x, y, number = np.concatenate(xs), np.concatenate(ys), np.concatenate(numbers)
    return dt * np.arange(x.size), x, y, number


def track_of(t, x, y, **columns) -> Track:
    return Track(t=t, x=x, y=y, columns=columns, source="synthetic")


def assert_cover(segments, n):
    assert segments[0].row_start == 0 and segments[-1].row_end == n
    for before, after in zip(segments, segments[1:], strict=False):
        assert before.row_end == after.row_start


def test_serpentine_gives_alternating_passes_and_turns():
    t, x, y, _ = serpentine(n_passes=5)
    segments = segment_passes(track_of(t, x, y))
    assert [s.kind for s in segments] == ["pass", "turn"] * 4 + ["pass"]
    assert [s.index for s in segments if s.kind == "pass"] == [0, 1, 2, 3, 4]
    assert_cover(segments, len(t))
    for s in segments:
        assert (s.t0, s.t1) == (t[s.row_start], t[s.row_end - 1])
        if s.kind == "pass":
            assert np.ptp(x[s.row_start : s.row_end]) < 1e-9  # straight, on its line
            assert np.ptp(y[s.row_start : s.row_end]) > 150.0
        else:
            assert len(s) < 40


def test_pass_number_column_splits_a_straight_run():
    t = np.arange(200.0)
    y = 2.0 * t
    number = np.where(t < 100, 7, 8)
    segments = segment_passes(track_of(t, np.zeros(200), y, **{"pass": number}))
    assert [(s.kind, s.row_start, s.row_end) for s in segments] == [
        ("pass", 0, 100),
        ("pass", 100, 200),
    ]
    unused = segment_passes(track_of(t, np.zeros(200), y, **{"pass": np.ones(200)}))
    assert len(unused) == 1  # a constant pass number says nothing


def test_short_straight_runs_are_turns_and_parts_are_never_joined():
    t, x, y, _ = serpentine(n_passes=2, length=40.0)
    assert [s.kind for s in segment_passes(track_of(t, x, y))] == ["turn"]
    t, x, y, _ = serpentine(n_passes=1, length=300.0)
    part = (t >= t[len(t) // 2]).astype(int)
    segments = segment_passes(track_of(t, x, y, part=part))
    assert [(s.kind, s.row_end) for s in segments] == [("pass", len(t) // 2), ("pass", len(t))]


def test_select_a_pass_a_window_or_both():
    t, x, y, _ = serpentine(n_passes=3)
    track = track_of(t, x, y)
    second = track.select(pass_index=1)
    segment = [s for s in track.segments() if s.kind == "pass"][1]
    assert len(second) == len(segment)
    np.testing.assert_array_equal(second.t, t[segment.row_start : segment.row_end])
    window = track.select(window=(10.0, 20.0))
    np.testing.assert_array_equal(window.t, np.arange(10.0, 21.0))
    both = track.select(pass_index=1, window=(segment.t0, segment.t0 + 5.0))
    assert len(both) == 6


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({}, "select\\(\\) needs pass_index, window or part"),
        ({"pass_index": 3}, "pass_index=3 is out of range; the track has 3 passes \\(0..2\\)"),
        ({"pass_index": -1}, "pass_index=-1 is out of range"),
        ({"part": 1}, "part=1 is out of range; the track has parts 0..0"),
        ({"window": (-5.0, 10.0)}, "window \\(-5, 10\\) s is outside the track's 0..\\d+ s"),
        ({"window": (10.0, 5.0)}, "window \\(10.0, 5.0\\) s needs finite t0 < t1"),
        ({"window": (1.0,)}, "window must be a pair of times"),
        ({"window": (10.2, 10.8)}, "selection window=\\(10.2, 10.8\\) s holds 0 fix\\(es\\)"),
    ],
)
def test_select_errors_name_the_values(kwargs, message):
    t, x, y, _ = serpentine(n_passes=3)
    with pytest.raises(TrackError, match="synthetic: " + message):
        track_of(t, x, y).select(**kwargs)


def test_trajectory_of_a_pass_follows_the_fixes():
    t, x, y, _ = serpentine(n_passes=3)
    one = track_of(t, x, y).select(pass_index=1)
    trajectory = one.trajectory()
    assert isinstance(trajectory, Trajectory)
    assert trajectory.t_start == pytest.approx(one.t[0])
    assert trajectory.t_end == pytest.approx(one.t[-1])
    middle = len(one) // 2
    np.testing.assert_allclose(trajectory.position([one.t[middle]])[0], one.xy[middle], atol=0.05)
    assert trajectory.speed([one.t[middle]])[0] == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize(
    ("t", "x", "message"),
    [
        ([], [], "empty track"),
        ([0.0], [0.0], "one-point track"),
        ([0.0, 1.0], [0.0, math.nan], "x\\[1\\] is not finite"),
        ([1.0, 0.0], [0.0, 1.0], "t\\[1\\]=0.0 s is before t\\[0\\]"),
    ],
)
def test_track_checks_its_arrays(t, x, message):
    with pytest.raises(TrackError, match="synthetic: " + message):
        Track(t=t, x=x, y=np.zeros(len(x)), source="synthetic")


def test_track_columns_must_match_and_are_read_only():
    with pytest.raises(TrackError, match="column 'flow' has shape \\(3,\\), not \\(2,\\)"):
        Track(t=[0, 1], x=[0, 1], y=[0, 0], columns={"flow": [1, 2, 3]})
    track = Track(t=[0, 1], x=[0, 1], y=[0, 0], columns={"flow": [1, 2]})
    with pytest.raises(ValueError, match="read-only"):
        track.columns["flow"][0] = 5


@pytest.mark.shared_data
def test_montana_2014_has_many_passes_covering_the_track():
    path = TRACKS / "FarmerB_YE_YLD_2014_sec1west.zip"
    if not path.is_file():
        pytest.skip(f"../shared/data not found: {path}")
    track = load_track(path)
    segments = track.segments()
    assert isinstance(segments[0], Segment)
    assert_cover(segments, len(track))
    passes = [s for s in segments if s.kind == "pass"]
    assert len(passes) > 50
    lengths = [np.hypot(*np.ptp(track.xy[s.row_start : s.row_end], axis=0)) for s in passes]
    assert np.median(lengths) > 300.0  # the field is about 1.3 km long
    longest = track.select(pass_index=int(np.argmax(lengths)))
    trajectory = longest.trajectory()
    assert 1.0 < trajectory.length / trajectory.duration < 3.0
