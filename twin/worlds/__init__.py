"""Worlds as data (walls, boxes, cylinders, moving obstacles, robots, markers) and their MuJoCo scene."""

from twin.worlds.world import (
    BUILTIN_WORLDS,
    SHAPES,
    Box,
    Cylinder,
    Marker,
    MovingObstacle,
    OtherRobot,
    Wall,
    World,
    load_config_world,
    load_world,
    outlines,
    world_from_dict,
    world_to_dict,
)

__all__ = [
    "BUILTIN_WORLDS",
    "SHAPES",
    "Box",
    "Cylinder",
    "Marker",
    "MovingObstacle",
    "OtherRobot",
    "Wall",
    "World",
    "load_config_world",
    "load_world",
    "outlines",
    "world_from_dict",
    "world_to_dict",
]
