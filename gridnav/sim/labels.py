"""Instance and class labels of a MuJoCo scene's geoms, for ``render-scene --segmentation``.

Every geom a view can show (in one of the geom groups MuJoCo draws by default, 0–2, and not
fully transparent) belongs to one *instance* and each instance to one *class*:

- the instance is the scene's ``<custom><text name="gridnav_instance:GEOM" data="..."/>``
  (what ``gridnav import-mesh`` writes: one per placed object), else the geom's body when it
  is not the world body (the geoms of one body are one object), else the geom itself (its
  name, or ``geom_ID`` when it has none);
- the class is ``<text name="gridnav_class:GEOM" data="..."/>``, else the instance's name
  without its trailing number (``chair_2`` -> ``chair``, ``wall_0`` -> ``wall``); an instance
  has one class, its first geom's.

The name ``background`` is id 0's: an instance or class that would take it is renamed
``background_``.

Ids are given in the order of the geoms (id 0 is the background, no geometry: the sky);
:func:`scene_labels` returns the table (:class:`gridnav.data.layout.Labels`) and each geom's
instance id, which turns MuJoCo's segmentation render (geom ids) into the stored label maps.
"""

import re

import numpy as np

from gridnav.data.layout import Labels
from gridnav.data.schema import BACKGROUND
from gridnav.sim.render import import_mujoco

INSTANCE_TEXT = "gridnav_instance:"
CLASS_TEXT = "gridnav_class:"
#: The geom groups MuJoCo renders by default (``mjvOption.geomgroup``).
VISIBLE_GROUPS = (0, 1, 2)
_TRAILING_NUMBER = re.compile(r"(?:[_\-. ]*\d+)+$")


def scene_texts(model) -> dict[str, str]:
    """The scene's ``<custom><text>`` entries, name -> data."""
    mujoco = import_mujoco()

    texts = {}
    for i in range(model.ntext):
        start, size = int(model.text_adr[i]), int(model.text_size[i])
        data = bytes(model.text_data[start:start + size]).split(b"\0")[0].decode("utf-8", "replace")
        texts[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXT, i) or ""] = data
    return texts


def class_from_name(name: str) -> str:
    """An instance name without its trailing number: ``dining_leg0`` -> ``dining_leg``."""
    return _TRAILING_NUMBER.sub("", name) or name


def visible_geoms(model) -> np.ndarray:
    """Ids of the geoms a view can show: in a default-drawn group and not fully transparent."""
    alpha = np.where(model.geom_matid >= 0, model.mat_rgba[np.maximum(model.geom_matid, 0), 3],
                     model.geom_rgba[:, 3])
    return np.flatnonzero(np.isin(model.geom_group, VISIBLE_GROUPS) & (alpha > 0))


def scene_labels(model) -> tuple[Labels, np.ndarray]:
    """(the label table, (ngeom + 1,) uint16: the instance id of geom ``g`` at ``g + 1``, 0
    at 0 and for geoms no view shows), by the rules of the module docstring."""
    mujoco = import_mujoco()

    texts = scene_texts(model)
    instances: dict[str, int] = {BACKGROUND: 0}
    classes: dict[str, int] = {BACKGROUND: 0}
    instance_class = [0]
    lookup = np.zeros(model.ngeom + 1, dtype=np.uint16)
    for geom in visible_geoms(model):
        geom_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or ""
        body = int(model.geom_bodyid[geom])
        instance = (texts.get(INSTANCE_TEXT + geom_name) if geom_name else None) or (
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) if body > 0 else None) or (
            geom_name or f"geom_{geom}")
        label = (texts.get(CLASS_TEXT + geom_name) if geom_name else None) or class_from_name(instance)
        if instance == BACKGROUND or label == BACKGROUND:  # id 0's name is reserved: keep it apart
            instance, label = (f"{instance}_" if instance == BACKGROUND else instance,
                               f"{label}_" if label == BACKGROUND else label)
        if instance not in instances:
            instances[instance] = len(instances)
            instance_class.append(classes.setdefault(label, len(classes)))
        lookup[geom + 1] = instances[instance]
    return Labels(list(instances), np.array(instance_class, dtype=np.uint16), list(classes)), lookup


def label_maps(segmentation: np.ndarray, lookup: np.ndarray, labels: Labels) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's segmentation render ((H, W, 2) int32: object id and type, -1 for nothing)
    as (instance, class) uint16 maps of the label table."""
    mujoco = import_mujoco()

    is_geom = segmentation[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    instance = lookup[np.where(is_geom, segmentation[..., 0] + 1, 0)]
    return instance, labels.instance_class[instance]
