"""Shared fixtures: small scenes built from dicts."""

import copy

import pytest


def base_scene(surface="sphere", texture="noise", params=None, interpolation="bilinear", scale=0.2, **geometry):
    obj = {"surface": surface, "displacement": {"texture": texture, "params": params or {"size": [16, 8], "seed": 1},
                                                "scale": scale, "interpolation": interpolation}}
    obj.update(geometry)
    return {
        "name": f"test-{surface}",
        "camera": {"eye": [0.0, -4.0, 0.5], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0],
                   "fov_y_deg": 40.0, "resolution": [24, 24]},
        "objects": [obj],
        "lights": [{"kind": "point", "position": [3.0, -3.0, 3.0]}],
    }


@pytest.fixture
def scene_dict():
    return copy.deepcopy(base_scene())
