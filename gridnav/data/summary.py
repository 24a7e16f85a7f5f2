"""``gridnav info``: the facts about a grid file a user checks first."""


import numpy as np

from gridnav.data.dataset import GridFile


def summary(path) -> dict:
    """JSON-safe summary of the grid file at ``path`` (or an http(s) URL): names, counts,
    sizes, noise, camera, dataset card."""
    with GridFile(path) as grid:
        path = grid.path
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
            "segmentation": None if grid.labels is None else {
                "instances": len(grid.labels.instance_name) - 1, "classes": grid.labels.class_name[1:]},
            "grid_step_m": grid.grid_step_m,
            "noise": {"model": grid.noise.model, "ratio": grid.noise.ratio, "yaw_deg": grid.noise.yaw_deg,
                      "seed": grid.noise.seed},
            "camera": {"fovy_deg": _json_number(camera.fovy_deg), "height_m": _json_number(camera.height_m),
                       "undistorted": camera.undistorted},
            "occupancy_map": grid.occupancy is not None,
            "file_size_bytes": grid.size_bytes,
            "card": grid.card.as_dict(),
        }


def rows(facts: dict) -> list[tuple[str, str]]:
    """(name, text) lines of a summary, as ``gridnav info`` and ``gridnav card`` show them."""
    noise = facts["noise"]
    noise_text = noise["model"] if noise["model"] == "none" else (
        f"{noise['model']}, ratio {noise['ratio']:g} of the step, yaw {noise['yaw_deg']:g} deg, seed {noise['seed']}")
    camera = facts["camera"]
    return [
        ("environment", f"{facts['env_name']} ({facts['source']})"),
        ("schema", f"{facts['schema']} {facts['schema_version']}, written by gridnav {facts['created_with']}"),
        ("states", f"{facts['states']} ({facts['cells']} cells x 4 rotations)"),
        ("views", f"{facts['views_per_state']} per state, {facts['valid_views']} valid, "
                  f"{facts['image_width']}x{facts['image_height']} RGB{', depth' if facts['depth'] else ''}"),
        *_segmentation_rows(facts.get("segmentation")),
        ("grid step", f"{facts['grid_step_m']:g} m"),
        ("noise", noise_text),
        ("camera", f"fovy {_or_unknown(camera['fovy_deg'], 'deg')}, height {_or_unknown(camera['height_m'], 'm')}, "
                   f"{'undistorted' if camera['undistorted'] else 'distorted'}"),
        ("file size", f"{facts['file_size_bytes'] / 2**20:.2f} MiB"),
    ]


def _segmentation_rows(segmentation) -> list[tuple[str, str]]:
    if not segmentation:
        return []
    classes = segmentation["classes"]
    named = ", ".join(classes[:8]) + (f" and {len(classes) - 8} more" if len(classes) > 8 else "")
    return [("segmentation", f"instance and class ids: {segmentation['instances']} instances of "
                             f"{len(classes)} classes ({named})")]


def card_rows(facts: dict) -> list[tuple[str, str]]:
    """(name, text) of the dataset card's fields that are set (a citation by its first line)."""
    card = facts["card"]
    lines = []
    for name in ("title", "license", "authors", "url", "description", "citation"):
        value = card.get(name)
        if not value:
            continue
        if name == "authors":
            value = "; ".join(value)
        elif name == "citation":
            value = value.strip().splitlines()[0] + (" ..." if len(value.strip().splitlines()) > 1 else "")
        lines.append((name, value))
    return lines or [("card", "none (no licence or citation recorded; `gridnav annotate` adds them)")]


def _or_unknown(value, unit: str) -> str:
    return "unknown" if value is None else f"{value:g} {unit}"


def _json_number(value: float):
    """NaN (unknown) as None, since JSON has no NaN."""
    return None if np.isnan(value) else value
