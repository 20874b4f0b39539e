"""Vehicle geometry, presets and the constraint circles of Hao et al. (2004), fig. 3a.

Conventions (used everywhere in GrainCart):

* lengths in metres, angles in radians, masses in kg, time in seconds;
* every vehicle has a *reference point* whose planar trajectory is planned or tracked:
  the combine's is its GNSS antenna, taken over the front (drive) axle; the tractor's is
  the midpoint of its rear axle (eqs 14-17) or of its drive axle (eqs 26-28); the cart's
  is the midpoint of its axle (the flat output, eqs 8-12);
* body-frame coordinates are x forward, y to the left of the reference point.

A :class:`Circle` is a constraint point of fig. 3a: a centre in the body frame and a radius.
Collision circles must not overlap between vehicles; the cart's *bin circle* is where the
combine's spout must stay for the grain to land in the cart (the paper's 2.5 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np

TractorModel = Literal["car", "diff"]
HitchMount = Literal["kingpin", "off_axle"]

TRACTOR_MODELS: tuple[str, ...] = ("car", "diff")
HITCH_MOUNTS: tuple[str, ...] = ("kingpin", "off_axle")


class VehicleError(ValueError):
    """A vehicle parameter is invalid; the message names the parameter."""


@dataclass(frozen=True)
class Circle:
    """Constraint circle in a vehicle's body frame: centre (x, y) [m], radius r [m]."""

    x: float
    y: float
    r: float


def _check_positive(obj, names: tuple[str, ...] | None = None) -> None:
    """Raise :class:`VehicleError` for any non-finite or non-positive float field."""
    owner = type(obj).__name__
    for f in fields(obj):
        if names is not None and f.name not in names:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value) or value <= 0:
            raise VehicleError(f"{owner}.{f.name} must be a positive finite number, got {value!r}")


def _rect_circles(
    front: float, rear: float, half_width: float, n_along: int, n_across: int = 1
) -> tuple[Circle, ...]:
    """A grid of equal circles covering the rectangle [-rear, front] x [-hw, hw]."""
    seg_x = (front + rear) / n_along
    seg_y = 2.0 * half_width / n_across
    r = 0.5 * math.hypot(seg_x, seg_y)
    return tuple(
        Circle(-rear + seg_x * (i + 0.5), -half_width + seg_y * (j + 0.5), r)
        for i in range(n_along)
        for j in range(n_across)
    )


@dataclass(frozen=True)
class Combine:
    """A combine harvester with its header and unloading auger.

    Attributes (body frame of the reference point, over the front axle):
        body_front: body ahead of the reference point [m] (header excluded).
        body_rear: body behind the reference point [m].
        body_width: overall body width [m].
        wheelbase: front (drive) to rear (steer) axle [m].
        header_width: cutting width of the header (platform) [m].
        header_depth: fore-aft depth of the header [m].
        header_gap: gap between the body front and the header's rear edge [m].
        spout_x, spout_y: auger spout (discharge) point, body frame [m].
        auger_pivot_x, auger_pivot_y: where the auger leaves the grain tank [m].
        tank_capacity_kg: grain tank capacity [kg].
        unload_rate_kg_s: auger discharge rate [kg/s].
        mass_empty_kg: mass with an empty tank [kg].
        max_speed: harvesting speed limit [m/s].
    """

    body_front: float
    body_rear: float
    body_width: float
    wheelbase: float
    header_width: float
    header_depth: float
    header_gap: float
    spout_x: float
    spout_y: float
    auger_pivot_x: float
    auger_pivot_y: float
    tank_capacity_kg: float
    unload_rate_kg_s: float
    mass_empty_kg: float
    max_speed: float

    def __post_init__(self) -> None:
        _check_positive(
            self,
            tuple(
                f.name
                for f in fields(self)
                if f.name not in ("spout_x", "spout_y", "auger_pivot_x", "auger_pivot_y")
            ),
        )
        if abs(self.spout_y) <= self.body_width / 2:
            raise VehicleError(
                f"Combine.spout_y={self.spout_y} puts the spout over the combine body "
                f"(|spout_y| must exceed body_width/2={self.body_width / 2})"
            )

    @property
    def header_front(self) -> float:
        """x of the header's cutting edge [m]."""
        return self.body_front + self.header_gap + self.header_depth

    @property
    def header_rear(self) -> float:
        """x of the header's rear edge [m]."""
        return self.body_front + self.header_gap

    def collision_circles(self, n_body: int = 3, n_header: int = 9) -> tuple[Circle, ...]:
        """``n_body`` circles covering the body plus ``n_header`` circles along the header.

        Fig. 3a uses one circle enclosing the whole body (``n_body=1``); for an 8.9 m body
        that circle reaches 4.8 m sideways, into the cart beside it, so three is the
        default. The header circles span it, the end ones at its outer edges.
        """
        body = _rect_circles(self.body_front, self.body_rear, self.body_width / 2.0, n_body)
        hx = self.header_rear + self.header_depth / 2.0
        half = self.header_width / 2.0
        ys = np.linspace(-half, half, max(n_header, 2))
        seg = self.header_width / (len(ys) - 1)
        r = max(self.header_depth / 2.0, 0.5 * math.hypot(seg, self.header_depth))
        return (*body, *(Circle(hx, float(y), r) for y in ys))

    def outline(self) -> dict[str, np.ndarray]:
        """Body and header rectangles as (4, 2) corner arrays in the body frame [m]."""
        return {
            "body": _rect(self.body_front, self.body_rear, self.body_width / 2.0),
            "header": _rect(self.header_front, -self.header_rear, self.header_width / 2.0),
        }


@dataclass(frozen=True)
class Tractor:
    """The tractor pulling the cart.

    Attributes (body frame of the rear-axle midpoint):
        wheelbase: rear to front axle, l in eqs 16 and 29 [m].
        track: wheel track (axle width between wheel centres) [m].
        body_front: body ahead of the rear axle [m].
        body_rear: body behind the rear axle, drawbar included [m].
        body_width: overall width [m].
        hitch_offset: drawbar hitch point behind the rear axle for the off-axle mount [m].
        max_steer: steering limit |psi| (eq. 13: pi/3) [rad].
        max_speed: road speed limit [m/s].
        max_reverse_speed: reversing speed limit [m/s] (fleet world only).
        max_yaw_rate: yaw-rate command limit for the differential-drive model [rad/s].
        max_accel: traction-limited acceleration [m/s^2].
        mass_kg: operating mass [kg].
    """

    wheelbase: float
    track: float
    body_front: float
    body_rear: float
    body_width: float
    hitch_offset: float
    max_steer: float = math.pi / 3
    max_speed: float = 8.0
    max_reverse_speed: float = 1.5
    max_yaw_rate: float = 0.8
    max_accel: float = 1.5
    mass_kg: float = 9000.0

    def __post_init__(self) -> None:
        _check_positive(self)
        if not self.max_steer < math.pi / 2:
            raise VehicleError(f"Tractor.max_steer={self.max_steer} must be below pi/2")

    def collision_circles(self, n: int = 2) -> tuple[Circle, ...]:
        """``n`` circles covering the body rectangle (two, rear and front, as in fig. 3a)."""
        return _rect_circles(self.body_front, self.body_rear, self.body_width / 2.0, n)

    def outline(self) -> dict[str, np.ndarray]:
        """Body rectangle as a (4, 2) corner array in the body frame [m]."""
        return {"body": _rect(self.body_front, self.body_rear, self.body_width / 2.0)}


@dataclass(frozen=True)
class Cart:
    """The grain cart (trailer) behind the tractor.

    Attributes (body frame of the axle midpoint):
        hitch_length: hitch point to axle, l in eqs 11-12 [m].
        bin_length, bin_width: top opening of the grain bin [m].
        bin_center_x: bin centre ahead of the axle [m] (0: over the axle).
        body_width: overall width, wheels included [m].
        capacity_kg: grain capacity [kg].
        mass_empty_kg: empty mass [kg].
        spout_radius: the spout must stay within this distance of the bin centre
            (the paper's 2.5 m for its 5 x 5 m bin) [m].
    """

    hitch_length: float
    bin_length: float
    bin_width: float
    bin_center_x: float
    body_width: float
    capacity_kg: float
    mass_empty_kg: float
    spout_radius: float

    def __post_init__(self) -> None:
        _check_positive(self, tuple(f.name for f in fields(self) if f.name != "bin_center_x"))
        if self.spout_radius > min(self.bin_length, self.bin_width) / 2.0:
            raise VehicleError(
                f"Cart.spout_radius={self.spout_radius} reaches outside the bin "
                f"({self.bin_length} x {self.bin_width} m)"
            )

    @property
    def bin_front(self) -> float:
        return self.bin_center_x + self.bin_length / 2.0

    @property
    def bin_rear(self) -> float:
        return self.bin_length / 2.0 - self.bin_center_x

    def collision_circles(self, n_along: int = 3, n_across: int = 2) -> tuple[Circle, ...]:
        """A grid of circles covering the bin (tongue excluded); a single row of circles
        around a 5 m wide bin would reach far past its sides."""
        half = max(self.bin_width, self.body_width) / 2.0
        return _rect_circles(self.bin_front, self.bin_rear, half, n_along, n_across)

    def bin_circle(self) -> Circle:
        """The region the spout must stay in (eq. 13's auger-over-cart constraint)."""
        return Circle(self.bin_center_x, 0.0, self.spout_radius)

    def outline(self) -> dict[str, np.ndarray]:
        """Bin rectangle and tongue polyline in the cart's body frame [m]."""
        return {
            "bin": _rect(self.bin_front, self.bin_rear, self.bin_width / 2.0),
            "tongue": np.array([[self.bin_front, 0.0], [self.hitch_length, 0.0]]),
        }


def _rect(front: float, rear: float, half_width: float) -> np.ndarray:
    return np.array(
        [[front, half_width], [-rear, half_width], [-rear, -half_width], [front, -half_width]]
    )


@dataclass(frozen=True)
class VehicleSet:
    """Combine, tractor and cart with the tractor model, hitch mount and formation limits.

    Attributes:
        name: preset name.
        combine, tractor, cart: the vehicles.
        tractor_model: ``"car"`` (eqs 14-17) or ``"diff"`` (differential drive, eqs 26-28).
        mount: ``"kingpin"`` (hitch on the tractor axle, fig. 1a/b) or ``"off_axle"``
            (hitch ``tractor.hitch_offset`` behind the axle, fig. 1c/d).
        max_hitch: hitch-angle limit |beta| (eq. 13: pi/3) [rad].
        deviation_radius: R, the permitted deviation from the nominal cart path [m].
        clearance_margin: extra clearance added to every d_ij [m].
        sources: where each preset dimension comes from (or that it is an estimate).
    """

    name: str
    combine: Combine
    tractor: Tractor
    cart: Cart
    tractor_model: TractorModel = "diff"
    mount: HitchMount = "kingpin"
    max_hitch: float = math.pi / 3
    deviation_radius: float = 2.0
    clearance_margin: float = 0.0
    sources: dict[str, str] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.tractor_model not in TRACTOR_MODELS:
            raise VehicleError(
                f"tractor_model={self.tractor_model!r}: expected one of {TRACTOR_MODELS}"
            )
        if self.mount not in HITCH_MOUNTS:
            raise VehicleError(f"mount={self.mount!r}: expected one of {HITCH_MOUNTS}")
        for name in ("max_hitch", "deviation_radius"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise VehicleError(f"VehicleSet.{name} must be positive and finite, got {value}")
        if not self.max_hitch < math.pi / 2:
            raise VehicleError(f"VehicleSet.max_hitch={self.max_hitch} must be below pi/2")
        if not math.isfinite(self.clearance_margin) or self.clearance_margin < 0:
            raise VehicleError(
                f"VehicleSet.clearance_margin must be >= 0, got {self.clearance_margin}"
            )

    @property
    def hitch_offset(self) -> float:
        """Hitch point behind the tractor axle [m]: 0 for the kingpin mount."""
        return 0.0 if self.mount == "kingpin" else self.tractor.hitch_offset

    def nominal_offset(self) -> tuple[float, float]:
        """(dx, dy) of eqs 6-7: the cart axle in the combine frame that puts the bin
        centre exactly under the spout when both drive straight [m]."""
        return (self.combine.spout_x - self.cart.bin_center_x, self.combine.spout_y)

    def with_(self, **changes) -> VehicleSet:
        """A copy with fields replaced; nested ``combine``/``tractor``/``cart`` dicts merge."""
        for key in ("combine", "tractor", "cart"):
            if isinstance(changes.get(key), dict):
                changes[key] = replace(getattr(self, key), **changes[key])
        return replace(self, **changes)


def check_offset(vehicles: VehicleSet, dx: float, dy: float) -> None:
    """Raise :class:`VehicleError` if the cart at offset (dx, dy) overlaps the combine.

    The cart is placed straight behind the combine heading at (dx, dy) in the combine frame
    and its collision circles are checked against the combine's.
    """
    for name, value in (("dx", dx), ("dy", dy)):
        if not math.isfinite(value):
            raise VehicleError(f"offset {name}={value} is not finite")
    for cc in vehicles.combine.collision_circles():
        for kc in vehicles.cart.collision_circles():
            gap = math.hypot(dx + kc.x - cc.x, dy + kc.y - cc.y) - cc.r - kc.r
            if gap < 0:
                raise VehicleError(
                    f"offset (dx={dx}, dy={dy}) puts the cart inside the combine: cart circle "
                    f"at ({kc.x:.2f}, {kc.y:.2f}) overlaps combine circle at "
                    f"({cc.x:.2f}, {cc.y:.2f}) by {-gap:.2f} m"
                )


# --------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------

_FULL_SCALE_SOURCES = {
    "combine": "John Deere 9650 STS class. Body 8.9 m x 3.8 m and 3.6 m wheelbase: "
    "estimates from published 9650 STS brochure figures (overall length ~8.9 m without "
    "header, transport width ~3.8 m). 30 ft (9.14 m) platform (930 class): width from the "
    "model name, 1.9 m depth an estimate. Auger reach: spout 6.6 m left of the centreline "
    "(a ~21.6 ft unloading auger from a pivot at the rear of the tank), 1.5 m behind the "
    "front axle, so that the 5 m bin clears the header: estimates. Tank 300 bu "
    "(= 8,165 kg wheat at 27.2 kg/bu), unloading 3.3 bu/s (~90 kg/s): brochure class "
    "figures. Empty mass 16,000 kg: estimate.",
    "tractor": "John Deere 8120 MFD class: wheelbase 2.95 m (~116 in), track 2.3 m, body "
    "5.6 m x 2.6 m (rear axle 1.0 m from the tail incl. drawbar), hitch 0.5 m behind the "
    "axle for the off-axle mount, 9,000 kg: estimates from published specifications.",
    "cart": "J&M 1075 class (~1,075 bu): capacity 29,240 kg (1,075 bu x 27.2 kg/bu), empty "
    "mass 6,100 kg (estimate), hitch-to-axle 5.5 m (estimate). Bin opening 5.0 x 5.0 m "
    "with the 2.5 m spout radius as the paper states (the real 1075 bin is narrower, "
    "~3.5 m: the paper's value is kept for reproduction).",
    "limits": "steering and hitch limits pi/3 (eq. 13); R = 2.0 m (the paper bases R on the "
    "cart dimensions; 2.0 m keeps the spout inside the 2.5 m bin circle with margin).",
}


def full_scale(**changes) -> VehicleSet:
    """The paper's full-scale set: JD 9650 STS class combine, 8120 class tractor, J&M 1075
    class cart (see ``VehicleSet.sources`` for every dimension's origin)."""
    vs = VehicleSet(
        name="full-scale",
        combine=Combine(
            body_front=1.6,
            body_rear=7.3,
            body_width=3.8,
            wheelbase=3.6,
            header_width=9.14,
            header_depth=1.9,
            header_gap=0.4,
            spout_x=-1.5,
            spout_y=6.6,
            auger_pivot_x=-3.5,
            auger_pivot_y=1.4,
            tank_capacity_kg=8165.0,
            unload_rate_kg_s=90.0,
            mass_empty_kg=16000.0,
            max_speed=3.0,
        ),
        tractor=Tractor(
            wheelbase=2.95,
            track=2.3,
            body_front=4.6,
            body_rear=1.0,
            body_width=2.6,
            hitch_offset=0.5,
            max_speed=8.0,
            max_yaw_rate=0.8,
            max_accel=1.5,
            mass_kg=9000.0,
        ),
        cart=Cart(
            hitch_length=5.5,
            bin_length=5.0,
            bin_width=5.0,
            bin_center_x=0.5,
            body_width=5.0,
            capacity_kg=29240.0,
            mass_empty_kg=6100.0,
            spout_radius=2.5,
        ),
        tractor_model="car",
        mount="kingpin",
        deviation_radius=2.0,
        clearance_margin=0.1,
        sources=_FULL_SCALE_SOURCES,
    )
    return vs.with_(**changes) if changes else vs


def lab(**changes) -> VehicleSet:
    """The paper's 10 % scale laboratory set: two differential-drive Magellan Pro robots,
    the follower pulling a kingpin-mounted trailer (hitch axis through the drive-axle
    midpoint, as in the paper's Materials and Methods). Every length and mass is the
    full-scale preset scaled by 0.1 (masses by 0.1**3); speeds by 0.1**0.5 (Froude)."""
    fs = full_scale()
    s = 0.1
    vs = VehicleSet(
        name="lab",
        combine=_scaled(fs.combine, s),
        tractor=_scaled(fs.tractor, s),
        cart=_scaled(fs.cart, s),
        tractor_model="diff",
        mount="kingpin",
        deviation_radius=fs.deviation_radius * s,
        clearance_margin=fs.clearance_margin * s,
        sources={"all": "full-scale preset scaled to 10 % as the paper's robots were"},
    )
    return vs.with_(**changes) if changes else vs


_UNSCALED = {"max_steer"}
_MASS = ("_kg",)
_SPEED = {"max_speed", "max_reverse_speed"}


def _scaled(obj, s: float):
    out = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.name in _UNSCALED:
            out[f.name] = value
        elif f.name.endswith(_MASS):
            out[f.name] = value * s**3
        elif f.name in _SPEED:
            out[f.name] = value * s**0.5
        elif f.name == "max_yaw_rate":
            out[f.name] = value / s**0.5
        elif f.name == "unload_rate_kg_s":
            out[f.name] = value * s**2.5
        elif f.name == "max_accel":
            out[f.name] = value
        else:
            out[f.name] = value * s
    return replace(obj, **out)


PRESETS = {"full-scale": full_scale, "lab": lab}


def preset(name: str, **changes) -> VehicleSet:
    """A named preset (``"full-scale"`` or ``"lab"``), optionally with fields replaced."""
    try:
        factory = PRESETS[name]
    except KeyError:
        raise VehicleError(f"unknown preset {name!r}: expected one of {sorted(PRESETS)}") from None
    return factory(**changes)
