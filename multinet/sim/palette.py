"""Colours of the simulated world under each condition, as lookup tables the renderer indexes.

The renderer never computes a colour per pixel. It computes small integers per pixel (how much
path, which texture level, which patch level, how much haze or headlight; or which material,
shade and light for an object) and gathers the final RGB from one table built here once per
condition. That keeps a stereo frame well under a millisecond, and keeps every condition's look
in this one file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multinet.sim.world import Condition

# ground table dimensions: light level x path blend x texture detail x patch
N_BLEND, N_DETAIL, N_PATCH, N_LIGHT = 12, 12, 8, 16
N_GROUND = N_BLEND * N_DETAIL * N_PATCH * N_LIGHT
# object table: material x shade x light level
N_MATERIAL, N_SHADE = 16, 8
N_OBJECT = N_MATERIAL * N_SHADE * N_LIGHT
N_SKY = 32  # sky gradient levels, horizon (0) to zenith
SKY_BASE = N_GROUND
TREELINE = SKY_BASE + N_SKY  # one entry: the distant treeline silhouette
OBJECT_BASE = TREELINE + 1  # objects last: their indices exceed all others (see render.py)
N_TABLE = OBJECT_BASE + N_OBJECT

# materials of objects (rows of the object table); -1 in an atlas means transparent
LEAF_DARK, LEAF, LEAF_LIGHT, CONE_ORANGE, CONE_WHITE, CARDBOARD, TAPE = range(7)
CAR_BODY, CAR_WINDOW, TYRE, CAR_LIGHT, BARK = range(7, 12)

_MATERIALS = np.array(
    [
        [40, 80, 32],
        [58, 108, 42],
        [88, 138, 58],  # leaves
        [235, 100, 20],
        [240, 240, 235],  # cone
        [170, 128, 78],
        [205, 180, 120],  # box
        [200, 30, 35],
        [25, 28, 35],
        [18, 18, 18],
        [255, 60, 40],
        [90, 66, 44],  # car, bark
        [0, 0, 0],
        [0, 0, 0],
        [0, 0, 0],
        [0, 0, 0],
    ],
    dtype=np.float64,
)


@dataclass(frozen=True)
class Look:
    """The colours of one condition; values are linear-ish RGB in 0..255."""

    sky_horizon: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    treeline: tuple[float, float, float]
    grass: tuple[float, float, float]
    dirt: tuple[float, float, float]
    path: tuple[float, float, float]
    puddle: tuple[float, float, float]
    brightness: float
    tint: tuple[float, float, float]
    night: bool
    dirt_patches: int  # how many of the N_PATCH levels are bare dirt (mud) off the path
    path_patches: int  # how many of the N_PATCH levels are puddles or mud on the path


def look_for(condition: Condition, surface: str) -> Look:
    """The colours for a condition and a path surface ('sidewalk' or 'trail')."""
    lighting, ground = condition.lighting, condition.ground
    path = (150, 150, 145) if surface == "sidewalk" else (150, 122, 88)
    grass, dirt = (70, 128, 44), (118, 96, 64)
    puddle = (120, 128, 136)
    dirt_patches, path_patches = 1, 0
    if ground == "wet":
        path = tuple(0.62 * c for c in path)  # type: ignore[assignment]
        grass, dirt = (52, 96, 38), (80, 62, 42)
        path_patches = 2
    elif ground == "mud":
        dirt = (92, 70, 46)
        path = (112, 96, 80) if surface == "sidewalk" else (104, 80, 56)
        puddle = (70, 56, 40)
        dirt_patches, path_patches = 4, 2
    sky = {
        "day": ((200, 215, 230), (95, 145, 215), (62, 96, 60), 1.0, (1.0, 1.0, 1.0)),
        "evening": ((235, 160, 105), (80, 80, 140), (45, 40, 50), 0.62, (1.12, 0.9, 0.78)),
        "night": ((22, 26, 40), (4, 6, 14), (8, 10, 14), 1.0, (0.95, 0.95, 1.05)),
    }[lighting]
    if ground == "wet" and lighting == "day":
        sky = ((175, 180, 188), (130, 138, 150), (55, 66, 62), 0.8, (0.95, 0.98, 1.02))
    return Look(
        sky[0],
        sky[1],
        sky[2],
        grass,
        dirt,
        path,
        puddle,
        sky[3],
        sky[4],
        lighting == "night",
        dirt_patches,
        path_patches,
    )


def _light(colour: np.ndarray, level: np.ndarray, look: Look) -> np.ndarray:
    """Apply a light level: haze towards the horizon colour by day, headlight gain at night."""
    f = level / (N_LIGHT - 1)
    c = colour * look.brightness * np.asarray(look.tint)
    if look.night:
        return c * (0.05 + 1.5 * f)
    return c * (1 - f) + np.asarray(look.sky_horizon) * f


def build_table(look: Look) -> np.ndarray:
    """The whole lookup table, (N_TABLE, 3) uint8: ground, then sky, then objects."""
    return np.concatenate([_ground(look), _sky(look), _objects(look)]).clip(0, 255).astype(np.uint8)


def _ground(look: Look) -> np.ndarray:
    """Ground colours, indexed ((light x N_BLEND + blend) x N_DETAIL + detail) x N_PATCH + patch."""
    li, b, d, p = np.meshgrid(
        np.arange(N_LIGHT),
        np.arange(N_BLEND),
        np.arange(N_DETAIL),
        np.arange(N_PATCH),
        indexing="ij",
    )
    b, d, p, li = (a.reshape(-1, 1).astype(np.float64) for a in (b, d, p, li))
    dn = d / (N_DETAIL - 1) * 2 - 1  # texture in [-1, 1]; level 0 is a crack or a joint
    dirt_w = np.clip((p - (N_PATCH - 1 - look.dirt_patches)) / max(look.dirt_patches, 1), 0, 1)
    off = np.asarray(look.grass) * (1 - dirt_w) + np.asarray(look.dirt) * dirt_w
    off = off * (1 + 0.28 * dn)
    on = np.asarray(look.path) * (1 + 0.12 * dn)
    on = np.where(d == 0, on * 0.62, on)
    wet = p >= N_PATCH - look.path_patches
    on = np.where(wet, np.asarray(look.puddle) * (1 + 0.05 * dn), on)
    w = b / (N_BLEND - 1)
    return _light(off * (1 - w) + on * w, li, look)


def _objects(look: Look) -> np.ndarray:
    m, s, li = np.meshgrid(
        np.arange(N_MATERIAL), np.arange(N_SHADE), np.arange(N_LIGHT), indexing="ij"
    )
    m, s, li = (a.reshape(-1, 1) for a in (m, s, li))
    base = _MATERIALS[m[:, 0]]
    shade = 0.5 + 0.7 * s / (N_SHADE - 1)
    colour = _light(base * shade, li.astype(np.float64), look)
    glow = (m == CAR_LIGHT)[:, 0]  # tail lights shine at night
    colour[glow] = np.maximum(colour[glow], base[glow] * 0.8)
    return colour


def _sky(look: Look) -> np.ndarray:
    f = (np.arange(N_SKY) / (N_SKY - 1))[:, None] ** 0.6
    sky = np.asarray(look.sky_horizon) * (1 - f) + np.asarray(look.sky_zenith) * f
    return np.concatenate([sky, np.asarray(look.treeline, dtype=np.float64)[None]])


def packed_table(table: np.ndarray) -> np.ndarray:
    """The table (N, 3) uint8 as (N,) uint32 whose bytes are r, g, b, 0 (one 4-byte gather)."""
    packed = np.zeros((len(table), 4), dtype=np.uint8)
    packed[:, :3] = table
    return packed.view(np.uint32).reshape(-1)
