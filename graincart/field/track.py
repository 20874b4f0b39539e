"""A combine's track from a yield monitor: fixes in local metres plus their attributes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graincart.field.cleaning import CleaningReport, clean_track, swath_width
from graincart.field.passes import Segment, segment_passes
from graincart.field.projection import project
from graincart.field.readers import TrackError, read_raw
from graincart.field.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class Track:
    """Fixes of one combine, in time order.

    Attributes:
        t: time of each fix [s] since the first fix kept from the file.
        x, y: position [m] in ``crs``, less ``origin``.
        columns: per-fix attributes in SI units (``flow`` [kg/s], ``yield`` [kg/ha],
            ``swath`` [m], ``heading`` [rad], ``moisture`` [%], ``pass``, ``harvesting``,
            ...; see :mod:`graincart.field.readers`), plus ``row`` (the file's 1-based
            line/record number of the fix) and ``part`` (0, 1, ...: the track is split
            into parts at logging gaps and position jumps).
        crs: the metric CRS of x, y (authority string or WKT).
        origin: (x, y) [m] in ``crs`` subtracted from the coordinates.
        source: the file it came from.
        swath_width_m: median cut width of the harvesting fixes [m]; None if unknown.
        report: what cleaning removed and assumed; None for an uncleaned track.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    crs: str = ""
    origin: tuple[float, float] = (0.0, 0.0)
    source: str = ""
    swath_width_m: float | None = None
    report: CleaningReport | None = None

    def __post_init__(self) -> None:
        where = self.source or "track"
        arrays = {name: np.array(getattr(self, name), dtype=float) for name in ("t", "x", "y")}
        n = len(arrays["t"])
        for name, values in arrays.items():
            if values.shape != (n,):
                raise TrackError(f"{where}: {name} has shape {values.shape}, expected ({n},)")
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise TrackError(f"{where}: {name}[{bad[0]}] is not finite ({values[bad[0]]})")
        if n == 0:
            raise TrackError(f"{where}: empty track (no fixes)")
        if n == 1:
            raise TrackError(f"{where}: one-point track; a track needs at least 2 fixes")
        back = np.flatnonzero(np.diff(arrays["t"]) < 0)
        if back.size:
            i = back[0] + 1
            raise TrackError(f"{where}: t[{i}]={arrays['t'][i]} s is before t[{i - 1}]")
        columns = {}
        for name, values in self.columns.items():
            values = np.array(values)
            if values.shape != (n,):
                raise TrackError(f"{where}: column {name!r} has shape {values.shape}, not ({n},)")
            columns[name] = values
        if not all(math.isfinite(v) for v in self.origin) or len(self.origin) != 2:
            raise TrackError(f"{where}: origin must be a finite (x, y) pair, got {self.origin}")
        for values in (*arrays.values(), *columns.values()):
            values.flags.writeable = False
        for name, values in arrays.items():
            object.__setattr__(self, name, values)
        object.__setattr__(self, "columns", columns)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    def __len__(self) -> int:
        return len(self.t)

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) positions [m]."""
        return np.column_stack([self.x, self.y])

    @property
    def n_parts(self) -> int:
        """Number of parts the track was split into at gaps and jumps."""
        part = self.columns.get("part")
        return 1 if part is None else int(np.unique(part).size)

    def segments(self, **kwargs) -> list[Segment]:
        """Passes and turns; keyword arguments go to :func:`segment_passes`."""
        return segment_passes(self, **kwargs)

    def select(
        self,
        pass_index: int | None = None,
        window: tuple[float, float] | None = None,
        part: int | None = None,
    ) -> Track:
        """The fixes of one pass (index among passes), a time window (t0, t1) [s, on
        ``t``], one part, or where several are given, the fixes they share."""
        if pass_index is None and window is None and part is None:
            raise TrackError(f"{self.source}: select() needs pass_index, window or part")
        keep = np.ones(len(self), dtype=bool)
        asked = []
        if part is not None:
            parts = np.unique(self.columns.get("part", np.zeros(len(self), dtype=int)))
            if not _is_int(part) or part not in parts:
                raise TrackError(
                    f"{self.source}: part={part!r} is out of range; the track has parts "
                    f"0..{parts.size - 1}"
                )
            keep &= self.columns.get("part", np.zeros(len(self), dtype=int)) == part
            asked.append(f"part={part}")
        if pass_index is not None:
            passes = [s for s in self.segments() if s.kind == "pass"]
            if not _is_int(pass_index) or not 0 <= pass_index < len(passes):
                raise TrackError(
                    f"{self.source}: pass_index={pass_index!r} is out of range; the track has "
                    f"{len(passes)} passes (0..{len(passes) - 1})"
                )
            chosen = passes[pass_index]
            rows = np.zeros(len(self), dtype=bool)
            rows[chosen.row_start : chosen.row_end] = True
            keep &= rows
            asked.append(f"pass_index={pass_index}")
        if window is not None:
            t0, t1 = self._check_window(window)
            keep &= (self.t >= t0) & (self.t <= t1)
            asked.append(f"window=({t0:g}, {t1:g}) s")
        if keep.sum() < 2:
            raise TrackError(
                f"{self.source}: selection {', '.join(asked)} holds {int(keep.sum())} fix(es); "
                f"a track needs at least 2"
            )
        columns = {name: values[keep] for name, values in self.columns.items()}
        return Track(
            t=self.t[keep],
            x=self.x[keep],
            y=self.y[keep],
            columns=columns,
            crs=self.crs,
            origin=self.origin,
            source=self.source,
            swath_width_m=swath_width(columns),
            report=self.report,
        )

    def _check_window(self, window: tuple[float, float]) -> tuple[float, float]:
        try:
            t0, t1 = (float(v) for v in window)
        except (TypeError, ValueError) as err:
            raise TrackError(
                f"{self.source}: window must be a pair of times (t0, t1) [s], got {window!r}"
            ) from err
        start, end = float(self.t[0]), float(self.t[-1])
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
            raise TrackError(f"{self.source}: window ({t0}, {t1}) s needs finite t0 < t1")
        if t0 < start or t1 > end:
            raise TrackError(
                f"{self.source}: window ({t0:g}, {t1:g}) s is outside the track's "
                f"{start:g}..{end:g} s"
            )
        return t0, t1

    def trajectory(self, **kwargs) -> Trajectory:
        """Smooth trajectory through the fixes (one part only); keyword arguments go to
        :meth:`Trajectory.from_samples`."""
        if self.n_parts > 1:
            raise TrackError(
                f"{self.source}: the track has {self.n_parts} parts (split at logging gaps "
                f"or position jumps); pick one with select(part=...) or select(window=...)"
            )
        kwargs.setdefault("name", Path(self.source).stem)
        return Trajectory.from_samples(self.t, self.xy, **kwargs)


def load_track(
    path: str | Path, *, crs: str | None = None, clean: bool = True, **clean_kw
) -> Track:
    """Read, project and (by default) clean a yield-monitor file.

    ``crs`` sets the CRS of the file's coordinates; ``clean_kw`` go to
    :func:`graincart.field.cleaning.clean_track`. With ``clean=False`` the rows are only
    projected and sorted by time (the file needs a time column).
    """
    raw = read_raw(path, crs=crs)
    if clean:
        track, _ = clean_track(raw, **clean_kw)
        return track
    if clean_kw:
        raise TrackError(f"{path}: {', '.join(clean_kw)} apply only with clean=True")
    if raw.time is None:
        raise TrackError(f"{path}: has no time column; load it with clean=True and assume_*")
    projected = project(raw)
    order = np.argsort(raw.time, kind="stable")
    columns = {name: values[order] for name, values in raw.columns.items()}
    columns["row"] = raw.rows[order]
    x, y = projected.x[order], projected.y[order]
    return Track(
        t=raw.time[order] - raw.time[order[0]],
        x=x - x[0],
        y=y - y[0],
        columns=columns,
        crs=projected.crs,
        origin=(float(x[0]), float(y[0])),
        source=raw.source,
        swath_width_m=swath_width(columns),
    )


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)
