"""``gridnav info``: the facts about a grid file a user checks first."""

from pathlib import Path

import numpy as np

from .dataset import GridFile


def summary(path) -> dict:
    """JSON-safe summary of the grid file at ``path``: names, counts, sizes, noise, camera."""
    path = Path(path)
    with GridFile(path) as grid:
        valid = grid.valid()
        camera = grid.camera
        return {
            "file": str(path),
            "env_name": grid.env_name,
            "source": grid.source,
            "schema": "gridnav.grid",
            "schema_version": grid.schema_version,
            "created_with": grid.created_with,
            "states": grid.num_states,
            "cells": len(np.unique(grid.cell, axis=0)),
            "views_per_state": grid.num_views,
            "valid_views": int(valid.sum()),
            "image_width": grid.image_size[1],
            "image_height": grid.image_size[0],
            "depth": grid.depth is not None,
            "grid_step_m": grid.grid_step_m,
            "noise": {"model": grid.noise.model, "ratio": grid.noise.ratio, "yaw_deg": grid.noise.yaw_deg,
                      "seed": grid.noise.seed},
            "camera": {"fovy_deg": _json_number(camera.fovy_deg), "height_m": _json_number(camera.height_m),
                       "undistorted": camera.undistorted},
            "occupancy_map": grid.occupancy is not None,
            "file_size_bytes": path.stat().st_size,
        }


def _json_number(value: float):
    """NaN (unknown) as None, since JSON has no NaN."""
    return None if np.isnan(value) else value
