"""Boundary conditions R = {S, x_S, ω_S, x_R, ω_R} of the discrete path (docs/method.md §1)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np


def rotate_about_z(v, degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    x, y, z = v
    return np.array([c * x - s * y, s * x + c * y, z])


@dataclass(frozen=True)
class BoundaryCondition:
    arclength: float
    segments: int
    source_position: tuple
    source_direction: tuple
    receiver_position: tuple
    receiver_direction: tuple
    receiver_angle_deg: Optional[float] = None

    @property
    def ds(self) -> float:
        return self.arclength / self.segments

    @property
    def n_free(self) -> int:
        return self.segments - 2

    @property
    def q(self) -> np.ndarray:
        """(x_R - x_S)/Δs - ω_S - ω_R: what the N free unit steps must sum to."""
        xs, xr = np.asarray(self.source_position), np.asarray(self.receiver_position)
        return (xr - xs) / self.ds - np.asarray(self.source_direction) - np.asarray(self.receiver_direction)

    @property
    def slack(self) -> float:
        """N - |q|: how far the free steps are from being pulled straight."""
        return self.n_free - float(np.linalg.norm(self.q))

    @property
    def feasible(self) -> bool:
        """Paths exist iff |q| <= N; |q| = N is a single path (measure zero), value 0."""
        return float(np.linalg.norm(self.q)) < self.n_free

    def world_points(self, y: np.ndarray) -> np.ndarray:
        """x_0..x_M from the generator's y_0..y_N (units of Δs, relative to x_1)."""
        xs, ws = np.asarray(self.source_position), np.asarray(self.source_direction)
        x1 = xs + self.ds * ws
        inner = x1 + self.ds * np.asarray(y)
        lead = np.broadcast_to(xs, inner.shape[:-2] + (1, 3))
        tail = np.broadcast_to(np.asarray(self.receiver_position, float), inner.shape[:-2] + (1, 3))
        return np.concatenate([lead, inner, tail], axis=-2)


def boundary_conditions(config) -> list[BoundaryCondition]:
    """The config's conditions: one, or the sweep grid (arclength major, angle minor)."""
    sweep = config.sweep
    lengths = sweep.arclength if sweep and sweep.arclength else [config.arclength]
    angles = sweep.receiver_angle_deg if sweep and sweep.receiver_angle_deg else [None]
    out = []
    for s in lengths:
        for angle in angles:
            direction = config.receiver.direction
            if angle is not None:
                direction = tuple(rotate_about_z(direction, angle))
            out.append(BoundaryCondition(float(s), config.segments, config.source.position,
                                         config.source.direction, config.receiver.position,
                                         direction, angle))
    return out
