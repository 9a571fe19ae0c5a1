"""Traffic scenarios on the corridor: demand, drivers, bottleneck, vehicle and colour mix.

A ``Scenario`` is parameters only; ``plan_departures`` turns it into the vehicles that will be
inserted (Poisson arrivals per route, class, colour, desired-speed factor), drawn from the
generator passed in. ``sim_fleet.traffic.sumo`` runs the plan in SUMO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_fleet.traffic.network import ROUTES

SUMO_CLASSES = ("car", "van", "truck", "bus")  # the vTypes of network/corridor.vtypes.xml
HEAVY_CLASSES = ("truck", "bus")
# Desired speed = factor * speed limit; factors are drawn normal and clipped to these bounds.
SPEED_FACTOR_BOUNDS = (0.5, 1.6)
SECONDS_PER_HOUR = 3600.0
SHARE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ColourShare:
    """A body colour (RGB 0..255) and its share of the fleet."""

    name: str
    rgb: tuple[int, int, int]
    share: float

    def __post_init__(self) -> None:
        if len(self.rgb) != 3 or not all(isinstance(c, int) and 0 <= c <= 255 for c in self.rgb):
            raise ValueError(f"colour {self.name!r} rgb must be 3 ints in 0..255, got {self.rgb!r}")
        if not self.share >= 0.0:
            raise ValueError(f"colour {self.name!r} share must be >= 0, got {self.share!r}")


# Dominated by white, black and grey, as real fleets are.
DEFAULT_COLOUR_MIX = (
    ColourShare("white", (240, 240, 238), 0.25),
    ColourShare("black", (22, 22, 24), 0.20),
    ColourShare("grey", (110, 112, 115), 0.18),
    ColourShare("silver", (190, 192, 195), 0.15),
    ColourShare("blue", (30, 60, 150), 0.08),
    ColourShare("red", (170, 25, 25), 0.07),
    ColourShare("green", (35, 100, 55), 0.03),
    ColourShare("beige", (205, 190, 155), 0.02),
    ColourShare("yellow", (225, 195, 40), 0.02),
)
DEFAULT_VEHICLE_MIX = (("car", 0.75), ("van", 0.12), ("truck", 0.08), ("bus", 0.05))


@dataclass(frozen=True)
class Demand:
    """Poisson arrivals in vehicles per hour at the corridor's entries.

    ``eastbound_veh_h`` enter at x=-150, ``westbound_veh_h`` at x=650, ``side_in_veh_h`` from
    the side road (``side_to_east_share`` of them turn east). ``eastbound_turn_off_share`` of
    the eastbound demand leaves by the side road (a left turn across the westbound flow),
    ``westbound_turn_off_share`` of the westbound demand (a right turn).
    """

    eastbound_veh_h: float
    westbound_veh_h: float
    side_in_veh_h: float = 0.0
    side_to_east_share: float = 0.5
    eastbound_turn_off_share: float = 0.0
    westbound_turn_off_share: float = 0.0

    def __post_init__(self) -> None:
        for name in ("eastbound_veh_h", "westbound_veh_h", "side_in_veh_h"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"demand {name} must be finite and >= 0, got {value!r}")
        for name in ("side_to_east_share", "eastbound_turn_off_share", "westbound_turn_off_share"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"demand {name} must be in [0, 1], got {value!r}")

    def route_rates_veh_h(self) -> dict[str, float]:
        """Arrival rate per route of ``sim_fleet.traffic.network.ROUTES``."""
        eb_off, wb_off = self.eastbound_turn_off_share, self.westbound_turn_off_share
        east = self.side_to_east_share
        return {
            "eb_through": self.eastbound_veh_h * (1.0 - eb_off),
            "eb_turn_off": self.eastbound_veh_h * eb_off,
            "wb_through": self.westbound_veh_h * (1.0 - wb_off),
            "wb_turn_off": self.westbound_veh_h * wb_off,
            "side_to_east": self.side_in_veh_h * east,
            "side_to_west": self.side_in_veh_h * (1.0 - east),
        }


@dataclass(frozen=True)
class Drivers:
    """Driver behaviour: desired speeds and SUMO's Krauss / LC2013 parameters.

    ``speed_factor_*`` scale the speed limit into a desired speed (cars and vans; trucks and
    buses use ``heavy_speed_factor_mean`` with the same spread). ``sigma`` is Krauss' driver
    imperfection (0..1). ``lc_speed_gain`` is LC2013's eagerness to change lanes for speed,
    ``lc_keep_right`` its eagerness to return right; ``lane_change_duration_s`` makes lane
    changes continuous instead of a jump.
    """

    speed_factor_mean: float = 1.0
    speed_factor_std: float = 0.1
    heavy_speed_factor_mean: float = 0.9
    sigma: float = 0.5
    lc_speed_gain: float = 1.0
    lc_keep_right: float = 1.0
    lane_change_duration_s: float = 3.0

    def __post_init__(self) -> None:
        low, high = SPEED_FACTOR_BOUNDS
        for name in ("speed_factor_mean", "heavy_speed_factor_mean"):
            value = getattr(self, name)
            if not low <= value <= high:
                raise ValueError(f"drivers {name} must be in [{low}, {high}], got {value!r}")
        if not 0.0 <= self.speed_factor_std <= 1.0:
            raise ValueError(
                f"drivers speed_factor_std must be in [0, 1], got {self.speed_factor_std!r}"
            )
        if not 0.0 <= self.sigma <= 1.0:
            raise ValueError(f"drivers sigma must be in [0, 1], got {self.sigma!r}")
        for name in ("lc_speed_gain", "lc_keep_right"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"drivers {name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= self.lane_change_duration_s <= 10.0:
            raise ValueError(
                f"drivers lane_change_duration_s must be in [0, 10], "
                f"got {self.lane_change_duration_s!r}"
            )


@dataclass(frozen=True)
class SignalPlan:
    """Fixed-time cycle of the downstream bottleneck lights (seconds per phase).

    Each light stops one direction after the drones (eastbound at x=560, westbound at x=-60);
    the other direction always passes.
    """

    green_s: float
    yellow_s: float
    red_s: float

    def __post_init__(self) -> None:
        for name in ("green_s", "yellow_s", "red_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"signal {name} must be finite and > 0, got {value!r}")

    def phase_at(self, t_s: float) -> str:
        """``"G"``, ``"y"`` or ``"r"`` (SUMO signal letters) at time ``t_s``."""
        return _phase(t_s, self.green_s, self.yellow_s, self.red_s)


@dataclass(frozen=True)
class JunctionSignalPlan:
    """Fixed-time control of the side-road junction: the main road's green and yellow, then
    the side road's (seconds). Main-road left turns yield to oncoming traffic."""

    main_green_s: float
    side_green_s: float
    yellow_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("main_green_s", "side_green_s", "yellow_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"junction signal {name} must be finite and > 0, got {value!r}")

    def main_phase_at(self, t_s: float) -> str:
        return _phase(t_s, self.main_green_s, self.yellow_s, self.side_green_s + self.yellow_s)

    def side_phase_at(self, t_s: float) -> str:
        return _phase(
            t_s - self.main_green_s - self.yellow_s,
            self.side_green_s,
            self.yellow_s,
            self.main_green_s + self.yellow_s,
        )


def _phase(t_s: float, green_s: float, yellow_s: float, red_s: float) -> str:
    into = t_s % (green_s + yellow_s + red_s)
    if into < green_s:
        return "G"
    return "y" if into < green_s + yellow_s else "r"


@dataclass(frozen=True)
class Scenario:
    """A named traffic situation. ``warmup_s`` of traffic runs before recording starts, so the
    road is already populated (and queues built) at the trajectory's t=0. Without a plan, a
    signal is switched off (the junction then gives way to the main road)."""

    name: str
    demand: Demand
    drivers: Drivers = Drivers()
    speed_limit_mps: float = 13.89
    bottleneck: SignalPlan | None = None
    junction: JunctionSignalPlan | None = None
    vehicle_mix: tuple[tuple[str, float], ...] = DEFAULT_VEHICLE_MIX
    colour_mix: tuple[ColourShare, ...] = DEFAULT_COLOUR_MIX
    warmup_s: float = 60.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.speed_limit_mps <= 40.0:
            raise ValueError(
                f"scenario {self.name!r} speed_limit_mps must be in [1, 40], "
                f"got {self.speed_limit_mps!r}"
            )
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 0.0):
            raise ValueError(
                f"scenario {self.name!r} warmup_s must be finite and >= 0, got {self.warmup_s!r}"
            )
        for cls, share in self.vehicle_mix:
            if cls not in SUMO_CLASSES or not share >= 0.0:
                raise ValueError(
                    f"scenario {self.name!r} vehicle_mix entry {(cls, share)!r}: "
                    f"class must be in {SUMO_CLASSES} and share >= 0"
                )
        for label, shares in (
            ("vehicle_mix", [s for _, s in self.vehicle_mix]),
            ("colour_mix", [c.share for c in self.colour_mix]),
        ):
            if abs(sum(shares) - 1.0) > SHARE_TOLERANCE:
                raise ValueError(
                    f"scenario {self.name!r} {label} shares sum to {sum(shares)!r}, not 1"
                )


@dataclass(frozen=True)
class PlannedVehicle:
    """One vehicle to insert: ``depart_s`` from the start of the simulation (warm-up included)."""

    vehicle_id: int
    depart_s: float
    route: str
    vehicle_class: str
    colour: tuple[int, int, int]
    speed_factor: float


def plan_departures(
    scenario: Scenario, horizon_s: float, rng: np.random.Generator
) -> tuple[PlannedVehicle, ...]:
    """Vehicles departing in ``[0, horizon_s)``, in departure order, with IDs 0, 1, 2, ..."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"horizon_s must be finite and >= 0, got {horizon_s!r}")
    departures: list[tuple[float, str]] = []
    for route, rate_veh_h in scenario.demand.route_rates_veh_h().items():
        if route not in ROUTES:
            raise ValueError(f"demand route {route!r} is not a network route")
        count = rng.poisson(rate_veh_h / SECONDS_PER_HOUR * horizon_s)
        departures += [(float(t), route) for t in rng.uniform(0.0, horizon_s, count)]
    departures.sort()
    return plan_classes(departures, scenario.drivers, scenario.vehicle_mix,
                        scenario.colour_mix, rng)


def plan_classes(departures: list[tuple[float, str]], drivers: Drivers,
                 vehicle_mix: tuple[tuple[str, float], ...],
                 colour_mix: tuple[ColourShare, ...], rng: np.random.Generator
                 ) -> tuple[PlannedVehicle, ...]:
    """The vehicles of ``(depart_s, route)`` departures in order, IDs 0, 1, 2, ...: class,
    colour and desired-speed factor drawn from the mixes and the drivers."""
    n = len(departures)
    classes = [c for c, _ in vehicle_mix]
    class_idx = rng.choice(len(classes), size=n, p=[s for _, s in vehicle_mix])
    colour_idx = rng.choice(len(colour_mix), size=n, p=[c.share for c in colour_mix])
    noise = rng.standard_normal(n) * drivers.speed_factor_std
    plan = []
    for i, (depart_s, route) in enumerate(departures):
        cls = classes[class_idx[i]]
        mean = (
            drivers.heavy_speed_factor_mean if cls in HEAVY_CLASSES else drivers.speed_factor_mean
        )
        plan.append(
            PlannedVehicle(
                vehicle_id=i,
                depart_s=depart_s,
                route=route,
                vehicle_class=cls,
                colour=colour_mix[colour_idx[i]].rgb,
                speed_factor=float(np.clip(mean + noise[i], *SPEED_FACTOR_BOUNDS)),
            )
        )
    return tuple(plan)


SCENARIOS = {
    s.name: s
    for s in (
        # Light traffic at 60 km/h: about 6 vehicles per km and direction.
        Scenario(
            name="free-flow",
            demand=Demand(
                eastbound_veh_h=350.0,
                westbound_veh_h=350.0,
                side_in_veh_h=60.0,
                eastbound_turn_off_share=0.05,
                westbound_turn_off_share=0.05,
            ),
            drivers=Drivers(
                speed_factor_mean=1.05, speed_factor_std=0.05, heavy_speed_factor_mean=0.95
            ),
            speed_limit_mps=16.67,
        ),
        # Demand above what the downstream lights let through: queues spill back through both
        # overlaps and stand still there for most of each red phase.
        Scenario(
            name="congestion",
            demand=Demand(
                eastbound_veh_h=2400.0,
                westbound_veh_h=2400.0,
                side_in_veh_h=60.0,
                eastbound_turn_off_share=0.03,
                westbound_turn_off_share=0.03,
            ),
            speed_limit_mps=13.89,
            bottleneck=SignalPlan(green_s=30.0, yellow_s=3.0, red_s=27.0),
            warmup_s=360.0,
        ),
        # Wide spread of desired speeds, slow heavy vehicles, eager lane changers that do not
        # hurry back right: many overtakes and vehicles side by side.
        Scenario(
            name="overtaking",
            demand=Demand(eastbound_veh_h=1400.0, westbound_veh_h=1400.0),
            drivers=Drivers(
                speed_factor_mean=1.05,
                speed_factor_std=0.2,
                heavy_speed_factor_mean=0.7,
                lc_speed_gain=10.0,
                lc_keep_right=0.1,
            ),
            speed_limit_mps=19.44,
            vehicle_mix=(("car", 0.70), ("van", 0.12), ("truck", 0.13), ("bus", 0.05)),
        ),
        # Heavy side-road traffic merging in and turning off at the junction (x=370), which
        # needs a signal: a give-way side road cannot enter 800 veh/h per direction. Main-road
        # queues at its red reach back into the overlap [300, 350].
        Scenario(
            name="merge",
            demand=Demand(
                eastbound_veh_h=800.0,
                westbound_veh_h=800.0,
                side_in_veh_h=600.0,
                eastbound_turn_off_share=0.1,
                westbound_turn_off_share=0.3,
            ),
            speed_limit_mps=13.89,
            junction=JunctionSignalPlan(main_green_s=35.0, side_green_s=25.0),
        ),
    )
}
