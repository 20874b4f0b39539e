"""Coordinates of a raw table -> metres in a metric CRS (UTM zone from the data if needed)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError, ProjError

from graincart.field.readers import WGS84, RawTable, TrackError

METRE_NAMES = ("metre", "meter", "m")


@dataclass(frozen=True)
class Projected:
    """Planar coordinates [m] of every row and the CRS they are in."""

    x: np.ndarray
    y: np.ndarray
    crs: str


def utm_crs(lon: float, lat: float) -> CRS:
    """WGS 84 / UTM CRS of the zone holding (lon, lat) [deg] (north or south)."""
    zone = int(math.floor((lon + 180.0) / 6.0)) % 60 + 1
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def parse_crs(crs: str | None, source: str) -> CRS:
    """The pyproj CRS of a WKT/authority string; a clear error naming ``source`` if not."""
    if crs is None:
        raise TrackError(f"{source}: unknown CRS: the file does not say; pass crs=...")
    try:
        parsed = CRS.from_user_input(crs)
    except CRSError as err:
        raise TrackError(f"{source}: cannot parse the CRS {_shorten(crs)!r}: {err}") from err
    if not (parsed.is_geographic or parsed.is_projected):
        raise TrackError(f"{source}: CRS {parsed.name!r} is neither geographic nor projected (2-D)")
    return parsed


def project(raw: RawTable) -> Projected:
    """Project ``raw`` to metres: metric projected CRSs are kept, others go to UTM."""
    src = parse_crs(raw.crs, raw.source)
    x, y = raw.x, raw.y
    _check_finite(raw, x, "x (longitude/easting)")
    _check_finite(raw, y, "y (latitude/northing)")
    if src.is_geographic:
        _check_range(raw, y, 90.0, "latitude")
        _check_range(raw, x, 180.0, "longitude")
    elif _is_metric(src):
        return Projected(x.copy(), y.copy(), src.to_string())
    lon, lat = _transform(raw, src, CRS.from_user_input(WGS84), x, y)
    dst = utm_crs(float(np.mean(lon)), float(np.mean(lat)))
    px, py = _transform(raw, src, dst, x, y)
    return Projected(px, py, dst.to_string())


def _is_metric(crs: CRS) -> bool:
    return all(
        axis.unit_name in METRE_NAMES and axis.unit_conversion_factor == 1.0
        for axis in crs.axis_info[:2]
    )


def _transform(
    raw: RawTable, src: CRS, dst: CRS, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    try:
        tx, ty = Transformer.from_crs(src, dst, always_xy=True).transform(x, y)
    except ProjError as err:
        raise TrackError(f"{raw.source}: cannot transform to {dst.name}: {err}") from err
    tx, ty = np.asarray(tx, dtype=float), np.asarray(ty, dtype=float)
    bad = ~(np.isfinite(tx) & np.isfinite(ty))
    if bad.any():
        raise TrackError(
            f"{raw.source}: {_rows(raw, bad)}: coordinates cannot be transformed "
            f"from {src.name} to {dst.name}"
        )
    return tx, ty


def _check_finite(raw: RawTable, values: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        raise TrackError(f"{raw.source}: {_rows(raw, bad)}: {what} is not a finite number")


def _check_range(raw: RawTable, values: np.ndarray, limit: float, what: str) -> None:
    bad = np.abs(values) > limit
    if bad.any():
        first = values[bad][0]
        raise TrackError(
            f"{raw.source}: {_rows(raw, bad)}: {what} {first:g} is outside "
            f"[-{limit:g}, {limit:g}] degrees"
        )


def _rows(raw: RawTable, bad: np.ndarray) -> str:
    """'line 7' or 'line 7 (and 3 more)' for the rows flagged in ``bad``."""
    rows = raw.rows[bad]
    more = f" (and {len(rows) - 1} more)" if len(rows) > 1 else ""
    return f"{raw.row_label} {rows[0]}{more}"


def _shorten(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."
