"""Procedural, seeded textures (128 x 128 RGB in [0, 1]): the bundled scenes' (made by
``tools/make_scenes.py``) and the texture pools of appearance randomisation
(:mod:`gridnav.sim.appearance`), which draw new colours and proportions for the same kinds.

Each generator takes a ``numpy.random.Generator`` and returns an (S, S, 3) float64 image.
"""

import cv2
import numpy as np

TEXTURE_SIZE = 128


def _noise(rng, size, scale):
    """Smooth value noise in [0, 1]: random values on a coarse grid, resized bicubically."""
    coarse = rng.random((max(2, size // scale), max(2, size // scale)))
    return cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def _colour(base, variation):
    return np.clip(np.asarray(base, dtype=np.float64)[None, None] * variation[..., None], 0, 1)


def texture_wood(rng, base=(0.55, 0.36, 0.2)):
    s = TEXTURE_SIZE
    y, x = np.mgrid[0:s, 0:s] / s
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (x * 3 + 0.15 * _noise(rng, s, 16) + 6 * y * 0.05) * 6)
    planks = (np.floor(y * 4) % 2) * 0.08
    return _colour(base, 0.8 + 0.25 * grain - planks + 0.1 * _noise(rng, s, 4))


def texture_tiles(rng, base=(0.85, 0.85, 0.82), grout=(0.35, 0.35, 0.35), tiles=4):
    s = TEXTURE_SIZE
    y, x = np.mgrid[0:s, 0:s]
    period = s // tiles
    jitter = rng.uniform(0.9, 1.05, (tiles, tiles))[(y // period) % tiles, (x // period) % tiles]
    image = _colour(base, jitter * (0.95 + 0.05 * _noise(rng, s, 8)))
    line = ((x % period) < 3) | ((y % period) < 3)
    image[line] = grout
    return image


def texture_carpet(rng, base=(0.35, 0.38, 0.45)):
    s = TEXTURE_SIZE
    return _colour(base, 0.85 + 0.2 * rng.random((s, s)) * _noise(rng, s, 8) + 0.1 * _noise(rng, s, 32))


def texture_stripes(rng, base=(0.85, 0.8, 0.65), stripe=(0.7, 0.55, 0.45), stripes=8):
    s = TEXTURE_SIZE
    x = np.mgrid[0:s, 0:s][1]
    image = _colour(base, 0.95 + 0.05 * _noise(rng, s, 16))
    image[(x // (s // stripes)) % 2 == 1] = np.asarray(stripe) * 0.95 + 0.05 * image[(x // (s // stripes)) % 2 == 1]
    return image


def texture_plaster(rng, base=(0.9, 0.88, 0.84)):
    s = TEXTURE_SIZE
    return _colour(base, 0.9 + 0.1 * _noise(rng, s, 8) + 0.04 * rng.random((s, s)))


def texture_marble(rng, base=(0.92, 0.92, 0.95)):
    s = TEXTURE_SIZE
    y, x = np.mgrid[0:s, 0:s] / s
    veins = np.abs(np.sin(2 * np.pi * (x + y + 0.6 * _noise(rng, s, 16)) * 3)) ** 0.3
    return _colour(base, 0.7 + 0.3 * veins)


def texture_bricks(rng, base=(0.62, 0.3, 0.22)):
    s = TEXTURE_SIZE
    y, x = np.mgrid[0:s, 0:s]
    rows = 8
    h = s // rows
    shift = (y // h) % 2 * (h)
    image = _colour(base, 0.85 + 0.2 * _noise(rng, s, 8))
    mortar = ((y % h) < 2) | (((x + shift) % (2 * h)) < 2)
    image[mortar] = (0.75, 0.72, 0.68)
    return image


TEXTURES = {
    "wood_light": lambda rng: texture_wood(rng, (0.75, 0.58, 0.38)),
    "wood_dark": lambda rng: texture_wood(rng, (0.42, 0.26, 0.15)),
    "tiles_kitchen": lambda rng: texture_tiles(rng, (0.82, 0.8, 0.74), (0.3, 0.28, 0.26), tiles=2),
    "tiles_blue": lambda rng: texture_tiles(rng, (0.45, 0.62, 0.82), (0.9, 0.9, 0.9), tiles=8),
    "tiles_white": lambda rng: texture_tiles(rng, (0.93, 0.93, 0.93), (0.55, 0.6, 0.65), tiles=6),
    "carpet_grey": lambda rng: texture_carpet(rng, (0.42, 0.43, 0.47)),
    "carpet_green": lambda rng: texture_carpet(rng, (0.3, 0.45, 0.32)),
    "wallpaper": lambda rng: texture_stripes(rng),
    "wallpaper_green": lambda rng: texture_stripes(rng, (0.75, 0.85, 0.7), (0.55, 0.7, 0.5), stripes=16),
    "plaster": lambda rng: texture_plaster(rng),
    "plaster_yellow": lambda rng: texture_plaster(rng, (0.95, 0.85, 0.55)),
    "marble": lambda rng: texture_marble(rng),
    "bricks": lambda rng: texture_bricks(rng),
    "fabric_red": lambda rng: texture_carpet(rng, (0.7, 0.2, 0.2)),
    "fabric_blue": lambda rng: texture_carpet(rng, (0.2, 0.3, 0.6)),
}

#: The kinds of texture a pool draws from, with the colours and proportions each takes.
KINDS = ("wood", "tiles", "carpet", "stripes", "plaster", "marble", "bricks")


def pool_recipes(pool: int, size: int) -> list[dict]:
    """``size`` texture recipes of pool ``pool`` (0: train, 1: test), each a JSON-safe dict:
    the kind, its colours and proportions, and the seed of its noise. Different pools are
    disjoint sets of textures: the same kinds, with other colours, proportions and noise."""
    recipes = []
    for index in range(size):
        rng = np.random.default_rng([pool, index, 0x7E57])
        kind = KINDS[index % len(KINDS)]
        base = [round(float(v), 3) for v in rng.uniform(0.15, 0.95, 3)]
        other = [round(float(v), 3) for v in rng.uniform(0.15, 0.95, 3)]
        recipe = {"kind": kind, "base": base, "seed": [pool, index]}
        if kind == "tiles":
            recipe.update(grout=other, tiles=int(rng.choice([2, 4, 8])))
        elif kind == "stripes":
            recipe.update(stripe=other, stripes=int(rng.choice([4, 8, 16])))
        recipes.append(recipe)
    return recipes


def recipe_image(recipe: dict) -> np.ndarray:
    """(S, S, 3) uint8 RGB: the texture a recipe of :func:`pool_recipes` describes."""
    rng = np.random.default_rng(recipe["seed"])
    kind, base = recipe["kind"], tuple(recipe["base"])
    if kind == "tiles":
        image = texture_tiles(rng, base, tuple(recipe["grout"]), tiles=recipe["tiles"])
    elif kind == "stripes":
        image = texture_stripes(rng, base, tuple(recipe["stripe"]), stripes=recipe["stripes"])
    else:
        image = {"wood": texture_wood, "carpet": texture_carpet, "plaster": texture_plaster,
                 "marble": texture_marble, "bricks": texture_bricks}[kind](rng, base)
    return (np.clip(image, 0, 1) * 255).round().astype(np.uint8)
