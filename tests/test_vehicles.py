"""Vehicle geometry: presets, constraint circles (fig. 3a), parameter validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graincart import vehicles as V


@pytest.mark.parametrize("name", sorted(V.PRESETS))
def test_presets_are_consistent(name):
    vs = V.preset(name)
    V.check_offset(vs, *vs.nominal_offset())
    dx, dy = vs.nominal_offset()
    # The nominal offset puts the bin centre under the spout.
    assert dx + vs.cart.bin_center_x == pytest.approx(vs.combine.spout_x)
    assert dy == pytest.approx(vs.combine.spout_y)
    assert vs.tractor.max_steer == pytest.approx(math.pi / 3)
    assert vs.max_hitch == pytest.approx(math.pi / 3)


def test_lab_is_ten_percent_of_full_scale():
    fs, lab = V.full_scale(), V.lab()
    assert lab.cart.hitch_length == pytest.approx(0.1 * fs.cart.hitch_length)
    assert lab.combine.header_width == pytest.approx(0.1 * fs.combine.header_width)
    assert lab.cart.capacity_kg == pytest.approx(1e-3 * fs.cart.capacity_kg)
    assert lab.tractor_model == "diff" and lab.mount == "kingpin"


@pytest.mark.parametrize("vehicle", ["combine", "tractor", "cart"])
def test_circles_cover_the_outline(vehicle):
    """Every outline corner and edge midpoint lies inside some constraint circle
    (the cart's tongue is left out: only the tractor-combine-bin geometry collides)."""
    obj = getattr(V.full_scale(), vehicle)
    circles = obj.collision_circles()
    for name, poly in obj.outline().items():
        if name == "tongue":
            continue
        pts = np.vstack([poly, (poly + np.roll(poly, -1, axis=0)) / 2])
        for x, y in pts:
            assert any(math.hypot(x - c.x, y - c.y) <= c.r + 1e-9 for c in circles), (x, y)


def test_combine_header_end_circles_sit_at_the_header_edges():
    c = V.full_scale().combine
    ys = sorted(k.y for k in c.collision_circles() if k.x > c.body_front)
    assert ys[0] == pytest.approx(-c.header_width / 2) and ys[-1] == pytest.approx(
        c.header_width / 2
    )


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"cart": {"hitch_length": 0.0}}, "Cart.hitch_length"),
        ({"tractor": {"wheelbase": -2.0}}, "Tractor.wheelbase"),
        ({"combine": {"header_width": float("nan")}}, "Combine.header_width"),
        ({"combine": {"spout_y": 1.0}}, "spout_y"),
        ({"tractor_model": "tank"}, "tractor_model"),
        ({"mount": "fifth-wheel"}, "mount"),
        ({"deviation_radius": 0.0}, "deviation_radius"),
        ({"cart": {"spout_radius": 9.0}}, "spout_radius"),
    ],
)
def test_bad_dimensions_are_named(changes, match):
    with pytest.raises(V.VehicleError, match=match):
        V.full_scale(**changes)


def test_offset_inside_the_combine_is_rejected():
    vs = V.full_scale()
    with pytest.raises(V.VehicleError, match="inside the combine"):
        V.check_offset(vs, -2.0, 2.0)
    with pytest.raises(V.VehicleError, match="unknown preset"):
        V.preset("mini")
