"""ActionTokenizer: VIMA's binning, its encode/decode grid mismatch, and q/-q canonicalisation."""

import numpy as np
import torch

from midas.policy.actions import ActionTokenizer, canonical_quaternion
from midas.policy.synthetic import synthetic_sample


def _actions(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return synthetic_sample(rng, n_steps=n).actions


def test_shapes_and_constant_dims():
    tok = ActionTokenizer()
    acts = _actions(np.random.default_rng(0), 7)
    bins = tok.encode(acts)
    assert bins.shape == (7, 6) and bins.dtype == torch.long
    assert tok.bins == (50, 100, 50, 100, 50, 50)
    out = tok.decode(bins[0])
    assert {k: v.shape for k, v in out.items()} == {
        "pose0_position": (2,),
        "pose0_rotation": (4,),
        "pose1_position": (2,),
        "pose1_rotation": (4,),
    }
    assert all(v.dtype == np.float32 for v in out.values())
    np.testing.assert_array_equal(out["pose0_rotation"], [0, 0, 0, 1])
    np.testing.assert_array_equal(out["pose1_rotation"][:2], [0, 0])


def test_round_trip_within_one_grid_step():
    rng = np.random.default_rng(1)
    for dims in (6, 12):
        tok = ActionTokenizer(action_dims=dims)
        acts = _actions(rng, 500)
        acts["pose1_rotation"] = canonical_quaternion(acts["pose1_rotation"])
        back = tok.decode(tok.encode(acts))
        for dim in tok.dims:
            span = (tok.high[dim.index] - tok.low[dim.index]) if dim.is_position else 2.0
            err = np.abs(back[dim.key][:, dim.index] - acts[dim.key][:, dim.index])
            assert err.max() <= span / (dim.bins - 1) + 1e-6, dim.name


def test_vima_grid_mismatch_is_reproduced():
    tok = ActionTokenizer(action_dims=12)
    acts = {
        "pose0_position": np.array([[0.75, 0.5]], np.float32),
        "pose0_rotation": np.array([[0, 0, 0, 1]], np.float32),
        "pose1_position": np.array([[0.25, -0.5]], np.float32),
        "pose1_rotation": np.array([[0, 0, 0, 1]], np.float32),
    }
    bins = tok.encode(acts)[0]
    assert bins[0] == 49 and bins[1] == 99  # top of the range -> last bin
    assert bins[5] == 49  # w = 1 -> bin 49 ...
    out = tok.decode(bins)
    assert abs(out["pose0_rotation"][3] - 0.96) < 1e-6  # ... which decodes to 0.96, as in VIMA
    assert abs(out["pose0_position"][0] - 0.74) < 1e-6


def test_decode_then_encode_returns_the_same_bins():
    tok = ActionTokenizer(action_dims=12)
    gen = torch.Generator().manual_seed(0)  # fixed: a draw of only near-zero quaternion bins decodes to identity
    bins = torch.stack([torch.randint(0, n, (300,), generator=gen) for n in tok.bins], dim=-1)
    bins[:, 5] = torch.randint(25, 50, (300,), generator=gen)  # keep w >= 0 so canonicalisation does not flip
    bins[:, 11] = torch.randint(25, 50, (300,), generator=gen)
    assert torch.equal(tok.encode(tok.decode(bins)), bins)


def test_every_place_rotation_decode_is_a_rotation_and_only_degenerate_ones_change():
    """All 50 x 50 (z, w) bin pairs: VIMA's value q = 2 * bin / 50 - 1 where that has a direction, identity where
    it does not (bins 25, 25 -> (0, 0, 0, 0), which put NaN into pybullet)."""
    tok = ActionTokenizer()
    z, w = torch.meshgrid(torch.arange(50), torch.arange(50), indexing="ij")
    bins = torch.zeros(2500, 6, dtype=torch.long)
    bins[:, 4], bins[:, 5] = z.reshape(-1), w.reshape(-1)
    rot = tok.decode(bins)["pose1_rotation"]
    vima = np.zeros((2500, 4), np.float32)
    vima[:, 2:] = 2.0 * (bins[:, 4:].numpy().astype(np.float32) / 50) - 1.0
    short = np.linalg.norm(vima, axis=1) < 0.1
    assert short.sum() == 21 and short[25 * 50 + 25]  # z, w in 0.04 * {-2..2} but not (+-2, +-2); (0, 0) is one
    np.testing.assert_array_equal(rot[~short], vima[~short])
    np.testing.assert_array_equal(rot[short], np.tile([0, 0, 0, 1], (21, 1)))
    assert (np.linalg.norm(rot, axis=1) >= 0.1).all()


def test_a_degenerate_pick_rotation_decodes_to_identity_in_12_dims():
    tok = ActionTokenizer(action_dims=12)
    bins = torch.tensor([[10, 20, 25, 25, 25, 25, 10, 20, 25, 25, 26, 49]])
    out = tok.decode(bins)
    np.testing.assert_array_equal(out["pose0_rotation"][0], [0, 0, 0, 1])
    np.testing.assert_allclose(out["pose1_rotation"][0], [0, 0, 0.04, 0.96], atol=1e-6)


def test_q_and_minus_q_give_the_same_tokens():
    tok = ActionTokenizer()
    acts = _actions(np.random.default_rng(2), 50)
    flipped = dict(acts, pose1_rotation=-acts["pose1_rotation"])
    assert torch.equal(tok.encode(acts), tok.encode(flipped))
    assert (tok.decode(tok.encode(acts))["pose1_rotation"][:, 3] >= 0).all()


def test_positions_clipped_and_bounds_from_meta_info():
    tok = ActionTokenizer.from_meta_info({"action_bounds": {"low": [0.25, -0.5, 0.0], "high": [0.75, 0.5, 0.32]}})
    assert tok.low.shape == (2,)
    acts = _actions(np.random.default_rng(3), 3)
    acts["pose0_position"] = np.array([[9.0, -9.0]] * 3, np.float32)
    out = tok.decode(tok.encode(acts))
    assert (out["pose0_position"][:, 0] <= 0.75).all() and (out["pose0_position"][:, 1] >= -0.5).all()
