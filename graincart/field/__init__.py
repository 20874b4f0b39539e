"""Fields and combine tracks: real yield-monitor files, cleaning, passes, trajectories."""

from graincart.field.cleaning import CleaningReport, clean_track
from graincart.field.passes import Segment, segment_passes
from graincart.field.readers import TrackError
from graincart.field.synthetic import default_trajectory, synthetic_field
from graincart.field.track import Track, load_track
from graincart.field.trajectory import Trajectory, TrajectoryError

__all__ = [
    "CleaningReport",
    "Segment",
    "Track",
    "TrackError",
    "Trajectory",
    "TrajectoryError",
    "clean_track",
    "default_trajectory",
    "load_track",
    "segment_passes",
    "synthetic_field",
]
