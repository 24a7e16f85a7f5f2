"""Appearance randomisation per view (``render-scene --randomize lights,materials,textures``),
for training on one appearance distribution and evaluating on another (sim-to-real).

Every view (view 0 included) is rendered after fresh draws from a generator seeded with
``(seed, state, view)``, so a file is the same whatever the number of workers or shards.
Each kind changes the scene's own values (the draws never accumulate):

- ``lights``: each light's diffuse colour is its own scaled by U(0.4, 1.6) and tinted by a
  factor per channel from U(0.8, 1.2); its direction is tilted by up to 30° (uniform in the
  tilt's cosine, any azimuth); a light that is not directional moves by U(-0.5, 0.5) m in x
  and y. The headlight's ambient and diffuse are scaled by U(0.5, 1.5).
- ``materials``: each material's RGB (and each geom's own RGBA where it has no material) is
  scaled by U(0.7, 1.3) and by a factor per channel from U(0.9, 1.1), clipped to [0, 1];
  opacity is kept.
- ``textures``: each opaque material takes, with probability ½, a texture drawn uniformly
  from the pool (else keeps its own), shown in its own colours (the material's RGB white,
  then jittered with ``materials``), repeated twice a metre on primitive geoms; on a mesh
  through its texture coordinates (``import-mesh`` gives every mesh some).

``pool``: ``train`` or ``test``, two disjoint sets of :data:`POOL_SIZE` procedural textures
(:func:`gridnav.sim.textures.pool_recipes`: the same kinds, other colours, proportions and
noise), as AI2-THOR's material randomisation splits its materials, so that a policy trained
on one pool can be evaluated on textures it never saw. The lights' and colours' draws are the
same distribution in both pools.

The file records every view's drawn values in ``observations/appearance`` (one column per
value, named in its ``columns`` attribute) and the pool's recipes (see data/README.md).
"""

from dataclasses import dataclass

import numpy as np

from gridnav.errors import GridnavError
from gridnav.sim.render import import_mujoco

KINDS = ("lights", "materials", "textures")
POOLS = ("train", "test")
POOL_SIZE = 24
#: Textures a metre on a primitive geom (texuniform) when a pool texture replaces its own.
POOL_REPEAT = 2.0
#: The stream of the appearance draws, apart from the view noise's (seed, state).
STREAM = 0xA99E
LIGHT_SCALE = (0.4, 1.6)
LIGHT_TINT = (0.8, 1.2)
LIGHT_TILT_DEG = 30.0
LIGHT_MOVE_M = 0.5
HEADLIGHT_SCALE = (0.5, 1.5)
COLOUR_SCALE = (0.7, 1.3)
COLOUR_TINT = (0.9, 1.1)
SWAP_PROBABILITY = 0.5


def parse_kinds(text: str | None) -> tuple[str, ...]:
    """``"lights,materials"`` -> ("lights", "materials"); the empty string or None -> ()."""
    if not text:
        return ()
    kinds = tuple(dict.fromkeys(k.strip() for k in str(text).split(",") if k.strip()))
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise GridnavError(f"--randomize: unknown kind {unknown[0]!r}; choose from {', '.join(KINDS)} "
                           f"(comma-separated, e.g. lights,materials,textures)")
    return kinds


@dataclass
class Randomization:
    """What to randomise (``kinds``), from which texture ``pool``, with which ``seed``."""

    kinds: tuple[str, ...]
    pool: str = "train"
    seed: int = 0

    def __post_init__(self):
        if self.pool not in POOLS:
            raise GridnavError(f"--randomize-pool must be train or test, got {self.pool!r}")

    def recipes(self) -> list[dict]:
        from gridnav.sim.textures import pool_recipes

        return pool_recipes(POOLS.index(self.pool), POOL_SIZE) if "textures" in self.kinds else []


def pool_model(scene, randomization: Randomization):
    """The scene compiled with the pool's textures added (``gridnav_pool_I``); the scene
    as it is when textures are not randomised."""
    from gridnav.sim.scene import compile_spec, load_model, load_spec
    from gridnav.sim.textures import recipe_image

    recipes = randomization.recipes()
    if not recipes:
        return load_model(scene)
    mujoco = import_mujoco()
    spec = load_spec(scene)
    for index, recipe in enumerate(recipes):
        image = recipe_image(recipe)
        texture = spec.add_texture(name=f"gridnav_pool_{index}", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                   width=image.shape[1], height=image.shape[0], nchannel=3)
        texture.data = image.tobytes()
    return compile_spec(spec, scene)


class Randomizer:
    """Applies a view's draws to a model (see the module docstring), from the model's own
    values kept at construction; :meth:`columns` names the values :meth:`apply` returns."""

    def __init__(self, model, randomization: Randomization):
        mujoco = import_mujoco()

        self.model, self.kinds, self.seed = model, randomization.kinds, randomization.seed
        self._base = {name: getattr(model, name).copy() for name in
                      ("light_diffuse", "light_dir", "light_pos", "mat_rgba", "geom_rgba", "mat_texid",
                       "mat_texrepeat", "mat_texuniform")}
        self._headlight = (model.vis.headlight.ambient.copy(), model.vis.headlight.diffuse.copy())
        self._pool = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, f"gridnav_pool_{i}")
                      for i in range(len(randomization.recipes()))]
        if "textures" in self.kinds and min(self._pool, default=0) < 0:
            raise GridnavError("the model lacks the pool's textures: compile it with gridnav.sim.appearance.pool_model")
        self._bare_geoms = np.flatnonzero(model.geom_matid < 0)
        self._opaque = np.flatnonzero(self._base["mat_rgba"][:, 3] >= 1.0)
        self._role = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
        self._directional = np.asarray(model.light_type == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, m) or f"material_{m}"
                 for m in range(model.nmat)]
        self._names = names

    def columns(self) -> list[str]:
        """The name of each value :meth:`apply` returns, in order."""
        columns = []
        if "lights" in self.kinds:
            for i in range(self.model.nlight):
                columns += [f"light{i}.{part}.{axis}" for part, axes in (("diffuse", "rgb"), ("dir", "xyz"),
                                                                        ("pos", "xyz")) for axis in axes]
            columns += [f"headlight.{part}.{c}" for part in ("ambient", "diffuse") for c in "rgb"]
        if "materials" in self.kinds or "textures" in self.kinds:
            columns += [f"material:{name}.rgb.{c}" for name in self._names for c in "rgb"]
        if "materials" in self.kinds:
            columns += [f"geom{g}.rgb.{c}" for g in self._bare_geoms for c in "rgb"]
        if "textures" in self.kinds:
            columns += [f"material:{name}.pool_texture" for name in self._names]
        return columns

    def apply(self, state: int, view: int) -> np.ndarray:
        """Set the model's appearance for view ``view`` of state ``state``; returns the drawn
        values (:meth:`columns`), float32. Call ``mj_kinematics`` before rendering (lights move)."""
        model, base = self.model, self._base
        rng = np.random.default_rng([self.seed, int(state), int(view), STREAM])
        for name, value in base.items():
            getattr(model, name)[...] = value
        values = []
        if "lights" in self.kinds:
            values += self._lights(rng)
        swapped = np.full(model.nmat, -1)
        if "textures" in self.kinds and len(self._opaque):
            take = rng.random(len(self._opaque)) < SWAP_PROBABILITY
            picks = rng.integers(0, len(self._pool), len(self._opaque))
            for material, pick in zip(self._opaque[take], picks[take]):
                swapped[material] = pick
                model.mat_texid[material, self._role] = self._pool[pick]
                model.mat_rgba[material, :3] = 1.0
                model.mat_texuniform[material] = 1
                model.mat_texrepeat[material] = (POOL_REPEAT, POOL_REPEAT)
        if "materials" in self.kinds:
            model.mat_rgba[:, :3] = _jittered(rng, model.mat_rgba[:, :3])
            model.geom_rgba[self._bare_geoms, :3] = _jittered(rng, model.geom_rgba[self._bare_geoms, :3])
        if "materials" in self.kinds or "textures" in self.kinds:
            values += model.mat_rgba[:, :3].ravel().tolist()
        if "materials" in self.kinds:
            values += model.geom_rgba[self._bare_geoms, :3].ravel().tolist()
        if "textures" in self.kinds:
            values += swapped.tolist()
        return np.asarray(values, dtype=np.float32)

    def _lights(self, rng) -> list[float]:
        model, base = self.model, self._base
        n = model.nlight
        scale = rng.uniform(*LIGHT_SCALE, (n, 1)) * rng.uniform(*LIGHT_TINT, (n, 3))
        model.light_diffuse[:] = base["light_diffuse"] * scale
        for i in range(n):
            model.light_dir[i] = _tilted(rng, base["light_dir"][i], LIGHT_TILT_DEG)
        move = rng.uniform(-LIGHT_MOVE_M, LIGHT_MOVE_M, (n, 2)) * ~self._directional[:, None]
        model.light_pos[:, :2] = base["light_pos"][:, :2] + move
        head = rng.uniform(*HEADLIGHT_SCALE)
        ambient, diffuse = self._headlight
        model.vis.headlight.ambient[:] = ambient * head
        model.vis.headlight.diffuse[:] = diffuse * head
        values = np.concatenate([model.light_diffuse, model.light_dir, model.light_pos], axis=1).ravel().tolist()
        return values + model.vis.headlight.ambient.tolist() + model.vis.headlight.diffuse.tolist()


def _jittered(rng, rgb: np.ndarray) -> np.ndarray:
    scale = rng.uniform(*COLOUR_SCALE, (len(rgb), 1)) * rng.uniform(*COLOUR_TINT, (len(rgb), 3))
    return np.clip(rgb * scale, 0.0, 1.0)


def _tilted(rng, direction, max_deg: float) -> np.ndarray:
    """``direction`` turned by an angle up to ``max_deg`` (uniform in its cosine) about a random axis."""
    d = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(d)
    if norm == 0:
        return d
    d = d / norm
    cos_tilt = rng.uniform(np.cos(np.radians(max_deg)), 1.0)
    azimuth = rng.uniform(0, 2 * np.pi)
    helper = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    sin_tilt = np.sqrt(1 - cos_tilt ** 2)
    return cos_tilt * d + sin_tilt * (np.cos(azimuth) * u + np.sin(azimuth) * v)
