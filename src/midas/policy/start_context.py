"""The start scene handed to every later step (`PolicyConfig.start_inject`): each object token of a step gets, through
a zero-initialised linear map, its own object's token from the episode's first observation.

Why: T5 rearrange_then_restore (and T17's restore) ends by putting each moved object back where it stood at the
start, a place the prompt never shows. The decoder keeps every past observation, so the start scene is in its
sequence, but at a restore step it has to find which step-0 token is the moved object, and the tokens cannot tell
it: they are dominated by where an object stands, so the moved object's current token is nearest its own step-0
token in 49% of T5's restore steps, chance being 45% (its crop ViT features would find it in 98%;
`benchmarks/restore_probe.py`, docs/policy.md). The released policy's place-x read spreads its attention over
the whole start scene, and its place x is within 5 bins in 71% of restore steps against 93% of the others.

The identity needs no learning: an object's slot is the same at every step (slots follow the episode's object
ids, in the data and in `PolicyRunner` alike), so slot n of step t is slot n of step 0. This module hands the
decoder that fact: "where this object started" becomes the current token's own feature. Zero-initialised, a
policy given it starts as the one without it (a release fine-tuned with it starts from its own decisions)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


class StartContext(nn.Module):
    """A bias-free linear map E -> E of each slot's step-0 object token, added to that slot's token at every step."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(dim, dim, bias=False)

    def forward(self, start: torch.Tensor, n_slots: int) -> torch.Tensor:
        """start (B, 1, N, V, E): step 0's object tokens (`encode_valid`'s, so zeros where a slot was not visible,
        and the bias-free map keeps them zero) -> (B, 1, n_slots, V, E), broadcast over steps. Episodes decoded in
        lockstep may pad to fewer slots later (a finished episode's observation is empty): the start's slots beyond
        `n_slots` are cut, and slots beyond the start's get nothing."""
        start = F.pad(start[:, :, :n_slots], (0, 0, 0, 0, 0, max(0, n_slots - start.shape[2])))
        return self.proj(start)
