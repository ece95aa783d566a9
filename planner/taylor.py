"""First-order Taylor lower bounds (15a)-(15c) for the program's super-level sets:
each returns (gradient, constant), exact at the reference point; (15c) uses the
corrected gradient (docs/model.md)."""

from __future__ import annotations

import numpy as np


def norm_tangent(v_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(15a): |v| >= u . v with u = v_ref / |v_ref| (the constant is zero)."""
    v_ref = np.asarray(v_ref, dtype=float)
    speed = np.maximum(np.linalg.norm(v_ref, axis=-1), 1e-9)
    return v_ref / speed[..., None], np.zeros(speed.shape)


def cube_tangent(v_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(15b): |v|^3 >= 3 |v_ref| v_ref . v - 2 |v_ref|^3."""
    v_ref = np.asarray(v_ref, dtype=float)
    speed = np.linalg.norm(v_ref, axis=-1)
    return 3.0 * speed[..., None] * v_ref, -2.0 * speed**3


def distance_tangent(q_ref: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(15c) corrected: |q - b| >= n . q - n . b with n = (q_ref - b) / |q_ref - b|."""
    diff = np.asarray(q_ref, dtype=float) - np.asarray(b, dtype=float)
    dist = np.maximum(np.linalg.norm(diff, axis=-1), 1e-9)
    n = diff / dist[..., None]
    return n, -np.sum(n * b, axis=-1)


def evaluate(tangent: tuple[np.ndarray, np.ndarray], x: np.ndarray) -> np.ndarray:
    grad, const = tangent
    return np.sum(grad * np.asarray(x, dtype=float), axis=-1) + const
