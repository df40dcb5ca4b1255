"""Small readers shared by the dataset modules (JSON, meshes, string fields) and ``require``."""

from __future__ import annotations

import json
import os

import numpy as np


def _as_str(v) -> str:
    """A str, bytes or 0-d / 1-element array of either -> str."""
    if isinstance(v, bytes):
        return v.decode("latin1")
    if isinstance(v, str):
        return v
    a = np.asarray(v)
    if a.size == 1:
        x = a.reshape(())[()]
        return x.decode("latin1") if isinstance(x, bytes) else str(x)
    raise ValueError(f"expected a string, found an array of shape {a.shape}")


def load_mesh_vertices(path) -> np.ndarray:
    """Vertices (V, 3) float64 of a mesh file (.obj / .ply, via trimesh, no processing)."""
    import trimesh

    mesh = trimesh.load(os.fspath(path), process=False, force="mesh")
    v = np.asarray(mesh.vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"{path}: no vertices read (found shape {v.shape})")
    return v


def read_json(path) -> dict:
    with open(path) as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e})") from None


def require(cond: bool, msg: str):
    if not cond:
        raise ValueError(msg)
