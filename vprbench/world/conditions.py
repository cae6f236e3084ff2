"""Lighting conditions: the radiances, lamp policy and camera settings of each condition.

Radiances are in arbitrary linear units; auto-exposure (``target``) maps each scene's
median radiance to a fixed level, so only ratios within a condition matter.
"""

from __future__ import annotations

from dataclasses import dataclass

from vprbench.world.plan import RGB


@dataclass(frozen=True)
class Condition:
    """One lighting condition (radiances in arbitrary linear units)."""

    name: str
    sky: float  # radiance of the view through windows, and of the sky outdoors
    sky_color: RGB
    ambient: float  # base ambient irradiance
    lamps: str  # "off" | "windowless" (rooms without windows, corridors) | "rooms" | "all"
    lamp_power: float
    lamp_color: RGB
    sun: float  # direct sun irradiance (0: overcast or night)
    sun_color: RGB
    target: float  # auto-exposure: median linear radiance of the scene after exposure
    noise: float  # sensor noise std (display units, 0..1)
    white_balance: RGB
    screen: float  # self-lit displays
    night: bool = False  # facade windows and lamp posts lit
    bloom: float = 0.0  # lens glare around blown-out highlights (sunny)
    blinds: float = 0.0  # share of rooms whose venetian blinds are lowered
    view: float = 1.0  # brightness of the view through windows relative to ``sky``


CONDITIONS: dict[str, Condition] = {
    # overcast daylight: bright diffuse windows, lamps only where no window is
    "cloudy": Condition(
        "cloudy",
        sky=2.2,
        sky_color=(0.92, 0.97, 1.05),
        ambient=0.12,
        lamps="windowless",
        lamp_power=0.9,
        lamp_color=(1.0, 0.96, 0.9),
        sun=0.0,
        sun_color=(1, 1, 1),
        target=0.26,
        noise=0.012,
        white_balance=(1.0, 1.0, 1.0),
        screen=0.5,
        view=0.3,
    ),
    # windows black, every lamp on (warm), a darker exposure and more sensor noise
    "night": Condition(
        "night",
        sky=0.02,
        sky_color=(0.35, 0.45, 0.8),
        ambient=0.01,
        lamps="all",
        lamp_power=1.0,
        lamp_color=(1.0, 0.74, 0.45),
        sun=0.0,
        sun_color=(1, 1, 1),
        target=0.12,
        noise=0.035,
        white_balance=(1.0, 0.93, 0.8),
        screen=0.9,
        night=True,
        blinds=0.25,
    ),
    # low sun: hard bright patches, blown windows and glare, half the blinds lowered
    "sunny": Condition(
        "sunny",
        sky=5.0,
        sky_color=(0.9, 0.96, 1.1),
        ambient=0.04,
        lamps="rooms",
        lamp_power=0.9,
        lamp_color=(1.0, 0.96, 0.9),
        sun=14.0,
        sun_color=(1.0, 0.92, 0.75),
        target=0.1,
        noise=0.01,
        white_balance=(1.0, 0.97, 0.9),
        screen=0.5,
        bloom=0.6,
        blinds=0.5,
    ),
    # outdoors by day: blue sky, sun with facade and tree shadows
    "day": Condition(
        "day",
        sky=0.8,
        sky_color=(0.8, 0.9, 1.1),
        ambient=0.45,
        lamps="off",
        lamp_power=0.0,
        lamp_color=(1, 1, 1),
        sun=1.5,
        sun_color=(1.0, 0.95, 0.82),
        target=0.2,
        noise=0.01,
        white_balance=(1.0, 1.0, 1.0),
        screen=0.3,
        bloom=0.3,
    ),
}
#: outdoor night: dark sky, sodium-like lamp posts, lit windows
OUTDOOR_NIGHT = Condition(
    "night",
    sky=0.004,
    sky_color=(0.3, 0.35, 0.6),
    ambient=0.01,
    lamps="all",
    lamp_power=5.0,
    lamp_color=(1.0, 0.72, 0.4),
    sun=0.0,
    sun_color=(1, 1, 1),
    target=0.06,
    noise=0.035,
    white_balance=(1.0, 0.92, 0.78),
    screen=0.9,
    night=True,
)


def condition_for(name: str, outdoor: bool) -> Condition:
    if outdoor and name == "night":
        return OUTDOOR_NIGHT
    return CONDITIONS[name]
