"""Continuous env actions <-> per-dimension bins, VIMA's discretisation (spec/vima-bench.md §6).

Each action is two poses (pick/push-start, place/push-end), each an (x, y) position and an (x, y, z, w)
quaternion: 12 numbers. On VIMA-Bench the pick rotation is always identity and rotations are yaw-only, so only
6 numbers vary (pick x, y; place x, y; place quaternion z, w); MIDAS tokenises just those by default.

Binning follows VIMA exactly, including its quirk: targets are cut on `linspace(0, 1, n)` (a step of
1/(n-1)) but decoded as bin/n (a step of 1/n). The decoded value therefore lies inside the bin it came from
(encode(decode(b)) == b) but is biased low near the top, e.g. w = 1 -> bin 49 -> 0.96. We keep it so that
numbers stay comparable with VIMA; the error is below one grid step everywhere."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from midas.contract import ACTION_HIGH, ACTION_KEYS, ACTION_LOW, is_rotation

POSITION_BINS = (50, 100)  # x, y
ROTATION_BINS = 50  # per quaternion component


@dataclass(frozen=True)
class ActionDim:
    """One tokenised number: which action key, which component of it, and how many bins."""

    key: str
    index: int
    bins: int

    @property
    def name(self) -> str:
        return f"{self.key}[{self.index}]"

    @property
    def is_position(self) -> bool:
        return self.key.endswith("position")


def _pos(key: str) -> list[ActionDim]:
    return [ActionDim(key, i, POSITION_BINS[i]) for i in range(2)]


def _rot(key: str, comps: Sequence[int]) -> list[ActionDim]:
    return [ActionDim(key, i, ROTATION_BINS) for i in comps]


DIMS_12 = (
    *_pos("pose0_position"),
    *_rot("pose0_rotation", range(4)),
    *_pos("pose1_position"),
    *_rot("pose1_rotation", range(4)),
)
DIMS_6 = (*_pos("pose0_position"), *_pos("pose1_position"), *_rot("pose1_rotation", (2, 3)))
IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0], np.float32)


def canonical_quaternion(q: np.ndarray) -> np.ndarray:
    """q and -q are the same rotation and the dataset holds both; flip to w >= 0 so one rotation has one
    target (otherwise the policy is trained towards two bins at once and decodes their average)."""
    q = np.asarray(q, np.float32)
    return np.where(q[..., 3:4] < 0, -q, q)


class ActionTokenizer:
    """Maps action dicts to LongTensor bins (T, D) and bins back to env.step-ready float32 arrays."""

    def __init__(
        self, low: Sequence[float] = tuple(ACTION_LOW), high: Sequence[float] = tuple(ACTION_HIGH), action_dims: int = 6
    ) -> None:
        if action_dims not in (6, 12):
            raise ValueError(f"action_dims must be 6 or 12, got {action_dims}")
        # Dataset bounds are 3-D (z up to 0.32); z is never predicted, so keep x and y.
        self.low = np.asarray(low, np.float32)[:2]
        self.high = np.asarray(high, np.float32)[:2]
        self.dims: tuple[ActionDim, ...] = DIMS_6 if action_dims == 6 else DIMS_12
        self.bins: tuple[int, ...] = tuple(d.bins for d in self.dims)

    @classmethod
    def from_meta_info(cls, meta_info: Mapping, action_dims: int = 6) -> ActionTokenizer:
        bounds = meta_info["action_bounds"]
        return cls(bounds["low"], bounds["high"], action_dims)

    @property
    def n_dims(self) -> int:
        return len(self.dims)

    def _normalise(self, dim: ActionDim, value: np.ndarray) -> np.ndarray:
        if dim.is_position:
            return (value - self.low[dim.index]) / (self.high[dim.index] - self.low[dim.index])
        return (value + 1.0) / 2.0

    def encode(self, actions: Mapping[str, np.ndarray]) -> torch.Tensor:
        """actions: ACTION_KEYS -> (T, 2) positions (a z column is ignored) / (T, 4) quaternions.
        Returns LongTensor (T, D): per dimension, the number of grid points of linspace(0, 1, n) strictly
        below the normalised value (torch.bucketize), after clipping it to [0, 1] so bins stay in range."""
        arrays = {k: np.asarray(actions[k], np.float32) for k in ACTION_KEYS}
        for key in ("pose0_rotation", "pose1_rotation"):
            arrays[key] = canonical_quaternion(arrays[key])
        columns = []
        for dim in self.dims:
            u = np.clip(self._normalise(dim, arrays[dim.key][..., dim.index]), 0.0, 1.0)
            grid = torch.linspace(0.0, 1.0, dim.bins)
            columns.append(torch.bucketize(torch.from_numpy(u.astype(np.float32)), grid))
        return torch.stack(columns, dim=-1).long()

    def decode(self, tokens: torch.Tensor | np.ndarray) -> dict[str, np.ndarray]:
        """tokens (..., D) -> ACTION_KEYS -> float32 (..., 2) / (..., 4). Untokenised numbers take their
        constant VIMA-Bench values (pick rotation identity, place quaternion x, y = 0).

        Decoded quaternions are VIMA's grid values, not normalised (the env takes q as q / |q|). Bins that
        decode to no rotation at all (`is_rotation`: e.g. z, w bins 25, 25 -> (0, 0, 0, 0), which the env
        refuses) decode to the identity instead: "no turn" is the safe reading of "no direction", and an
        action the env accepts keeps a rollout going. Every other decode is VIMA's value, unchanged."""
        tok = torch.as_tensor(tokens).long().cpu().numpy()
        lead = tok.shape[:-1]
        out = {
            "pose0_position": np.zeros((*lead, 2), np.float32),
            "pose0_rotation": np.broadcast_to(IDENTITY_QUATERNION, (*lead, 4)).copy(),
            "pose1_position": np.zeros((*lead, 2), np.float32),
            "pose1_rotation": np.broadcast_to(IDENTITY_QUATERNION, (*lead, 4)).copy(),
        }
        out["pose1_rotation"][..., :2] = 0.0
        for j, dim in enumerate(self.dims):
            u = tok[..., j].astype(np.float32) / dim.bins
            if dim.is_position:
                lo, hi = self.low[dim.index], self.high[dim.index]
                value = np.clip(lo + u * (hi - lo), lo, hi)
            else:
                value = np.clip(2.0 * u - 1.0, -1.0, 1.0)
            out[dim.key][..., dim.index] = value
        for key in ("pose0_rotation", "pose1_rotation"):
            out[key][~is_rotation(out[key])] = IDENTITY_QUATERNION
        return out
