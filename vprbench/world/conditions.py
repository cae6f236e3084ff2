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
    veil: float = 0.0  # wide veiling glare around blown-out highlights, relative to bloom
    blinds: float = 0.0  # share of rooms whose venetian blinds are lowered
    view: float = 1.0  # brightness of the view through windows relative to ``sky``
    # camera auto-exposure: the share (exponent) of a frame's brightness difference it
    # compensates, and the random frame-to-frame gain wobble (std, relative)
    auto_exposure: float = 0.25
    exposure_jitter: float = 0.03


CONDITIONS: dict[str, Condition] = {
    # overcast daylight through bright windows, every ceiling lamp on (as in COLD's
    # offices by day): the lamps light the rooms as at night, so the untrained CNN loses
    # little at night while pixel-level describers still see windows go dark;
    # calibrated at 64x256 and 128x512 with benchmarks/bench_world_profile.py (issue 24)
    "cloudy": Condition(
        "cloudy",
        sky=1.3,
        sky_color=(0.92, 0.97, 1.05),
        ambient=0.12,
        lamps="all",
        lamp_power=0.9,
        lamp_color=(1.0, 0.96, 0.9),
        sun=0.0,
        sun_color=(1, 1, 1),
        target=0.26,
        noise=0.012,
        white_balance=(1.0, 1.0, 1.0),
        screen=0.5,
        view=1.0,
        exposure_jitter=0.06,
    ),
    # COLD's night: windows black, every ceiling lamp on and the camera's auto-exposure and
    # white balance adapted to them, so interiors are about as bright as by day; moderate
    # sensor noise. The paper's baseline on FR-A loses nothing here (93.02 vs 92.22).
    "night": Condition(
        "night",
        sky=0.02,
        sky_color=(0.35, 0.45, 0.8),
        ambient=0.12,
        lamps="all",
        lamp_power=0.9,
        lamp_color=(1.0, 0.96, 0.9),
        sun=0.0,
        sun_color=(1, 1, 1),
        target=0.26,
        noise=0.015,
        white_balance=(1.0, 1.0, 1.0),
        screen=0.5,
        night=True,
    ),
    # COLD's hardest condition: low sun through the windows, hard patches on floors and
    # walls that blow out, saturated windows with glare and a wide veiling flare, half the
    # blinds lowered, lamps on, a camera whose gain wobbles from frame to frame (FR-A
    # baseline 81.41, 11 points under cloudy). Its auto-exposure compensates half of a
    # glaring frame's brightness (renderer 4): at a quarter, as by cloudy day, whole sunlit
    # rooms went white and one representative could not find them
    "sunny": Condition(
        "sunny",
        sky=5.0,
        sky_color=(0.9, 0.96, 1.1),
        ambient=0.04,
        lamps="all",
        lamp_power=0.9,
        lamp_color=(1.0, 0.96, 0.9),
        sun=32.0,
        sun_color=(1.0, 0.92, 0.75),
        target=0.2,
        noise=0.01,
        white_balance=(1.0, 0.97, 0.9),
        screen=0.5,
        bloom=0.7,
        veil=1.0,
        blinds=0.5,
        auto_exposure=0.5,
        exposure_jitter=0.06,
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
#: outdoor night: a city night sky with its glow, sodium-like lamp posts, lit windows, an
#: auto-exposure that brings the lit courtyard up to a normal frame brightness
OUTDOOR_NIGHT = Condition(
    "night",
    sky=0.08,
    sky_color=(0.3, 0.35, 0.6),
    ambient=0.25,
    lamps="all",
    lamp_power=3.0,
    lamp_color=(1.0, 0.72, 0.4),
    sun=0.0,
    sun_color=(1, 1, 1),
    target=0.18,
    noise=0.022,
    white_balance=(1.0, 0.92, 0.78),
    screen=0.9,
    night=True,
)


def condition_for(name: str, outdoor: bool) -> Condition:
    if outdoor and name == "night":
        return OUTDOOR_NIGHT
    return CONDITIONS[name]
