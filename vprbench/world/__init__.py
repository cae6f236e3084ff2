"""The embedded synthetic panoramic world: procedural buildings rendered as 360° panoramas.

>>> from vprbench.world import get_world
>>> world = get_world("synth-office-a", {"height": 32, "width": 128})
>>> table = world.records()                      # one row per image
>>> images = world.render_many(table["key"][:4])  # (4, 32, 128, 3) uint8
"""

from vprbench.world.environments import ENVIRONMENTS, EnvironmentSpec
from vprbench.world.params import WorldParams
from vprbench.world.world import RENDERER_VERSION, Room, World, get_world

__all__ = [
    "ENVIRONMENTS",
    "RENDERER_VERSION",
    "EnvironmentSpec",
    "Room",
    "World",
    "WorldParams",
    "get_world",
]
