"""Object encoder (VIMA Fig. 2a, spec/vima-bench.md §9): one token per object per view.

A small ViT reads the 32x32 crop (appearance), an MLP reads the normalised bounding box (where it is and how
big), and a fusion MLP merges the two. The same module encodes prompt images and observations, which is what
lets the policy match "the object in the prompt" with "the object on the table".

On top of VIMA's design, a *position path* (`bbox_fourier` > 0) adds one linear map of Fourier features of the
box straight onto the token, computed in fp32. Why: through VIMA's path the box reaches the token only after
four 0.02-std layers, beside appearance features ~300x larger (moving a box by 3 px changes its token by 3e-5
of its norm at init), and under bf16 autocast that contribution rounds away. The policy then never learns to
locate anything: on rotate (1000 demonstrations, 2M, batch 16) the pick-x bin was within 2 bins 16-20% of the
time even on *training* data after 1000 steps; with this path, 57% after 500 steps (a plain MLP on the box
alone reaches ~50% on held-out data: the oracle's pick point varies by ~3 cm around the box centre). Fourier
features make a sharp "which 1 cm bin" readout a linear function of the token.

It works on a flat list of (crop, bbox, view) entries: callers gather only the valid entries of whatever
(batch, steps, slots, views) layout they hold, so padding and invisible objects cost no compute."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from midas.data.objects import CROP_SIZE, VIEWS

PIXEL_MEAN = (0.3471, 0.3429, 0.3383)
PIXEL_STD = (0.3011, 0.2961, 0.2956)
BBOX_SCALE = (256.0, 128.0, 128.0, 256.0)  # VIMA's divisor for [x_centre, y_centre, h, w]
PATCH = 16
# The MLPs' nonlinearity (`PolicyConfig.object_activation`). VIMA's is ReLU; with it, every full-suite policy here
# ended with all 64 hidden units of the fusion MLP dead (never positive on any object, in both views) by
# pretraining step 1000, so the token carried the box alone and the crop ViT's appearance reached nothing: L1 and
# L2, which differ in textures only, ended alike in 1295 of 1300 episode pairs. GELU has no dead region and keeps
# the units alive, but in the recipe sweep that did not lift the tasks that need appearance (docs/policy.md, "The
# dead fusion"), so ReLU stays the default.
ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU}


class CropViT(nn.Module):
    """ViT over a 32x32 crop: 16x16 patches (4) plus a CLS token, pre-LN encoder, CLS output."""

    def __init__(self, width: int, layers: int, heads: int, dropout: float) -> None:
        super().__init__()
        n_patches = (CROP_SIZE // PATCH) ** 2
        self.register_buffer("mean", torch.tensor(PIXEL_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(PIXEL_STD).view(1, 3, 1, 1), persistent=False)
        self.patchify = nn.Conv2d(3, width, kernel_size=PATCH, stride=PATCH, bias=False)
        self.cls = nn.Parameter(torch.zeros(1, 1, width))
        self.pos = nn.Parameter(torch.randn(1, n_patches + 1, width) * 0.02)
        self.ln_pre = nn.LayerNorm(width)
        layer = nn.TransformerEncoderLayer(
            width, heads, 4 * width, dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.ln_post = nn.LayerNorm(width)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        """crops uint8 (M, 3, 32, 32) -> (M, width)."""
        x = (crops.float() / 255.0 - self.mean) / self.std
        # The patch embedding is a stride-16 16x16 conv, i.e. one matmul over flattened 16x16 patches; written as
        # that matmul because the conv kernel's fixed cost (~100 us on CPU) was a fifth of a policy step's ViT.
        # `patchify` stays a Conv2d so checkpoints keep its key and weight shape; only its weight is used.
        m, g = x.shape[0], CROP_SIZE // PATCH
        patches = x.view(m, 3, g, PATCH, g, PATCH).permute(0, 2, 4, 1, 3, 5).reshape(m, g * g, 3 * PATCH * PATCH)
        x = F.linear(patches, self.patchify.weight.flatten(1))  # (M, 4, width)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], dim=1) + self.pos
        x = self.encoder(self.ln_pre(x))
        return self.ln_post(x[:, 0])


class ObjectEncoder(nn.Module):
    """(crop, bbox, view) -> object token of width `embed_dim`. ViT shared across views; the bbox MLP and the
    fusion MLP are per view (as VIMA), since the same pixel box means different places in front and top."""

    def __init__(
        self,
        embed_dim: int,
        vit_width: int,
        vit_layers: int,
        vit_heads: int,
        dropout: float,
        n_views: int = len(VIEWS),
        bbox_fourier: int = 0,
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.vit = CropViT(vit_width, vit_layers, vit_heads, dropout)
        self.register_buffer("bbox_scale", torch.tensor(BBOX_SCALE), persistent=False)
        act = ACTIVATIONS[activation]
        self.bbox_mlp = nn.ModuleList(
            nn.Sequential(nn.Linear(4, vit_width), act(), nn.Linear(vit_width, vit_width)) for _ in range(n_views)
        )
        self.fusion = nn.ModuleList(
            nn.Sequential(nn.Linear(2 * vit_width, vit_width), act(), nn.Linear(vit_width, embed_dim))
            for _ in range(n_views)
        )
        self.embed_dim = embed_dim
        # Octaves 1, 2, 4, ... of pi * box; the raw box is kept too. Empty when bbox_fourier == 0 (VIMA's design).
        self.register_buffer("freqs", (2.0 ** torch.arange(bbox_fourier)) * torch.pi, persistent=False)
        self.position = (
            nn.ModuleList(nn.Linear(4 + 8 * bbox_fourier, embed_dim) for _ in range(n_views))
            if bbox_fourier > 0
            else None
        )

    def forward(self, crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor) -> torch.Tensor:
        """crops uint8 (M, 3, 32, 32), bboxes (M, 4) pixels, views long (M,) -> (M, embed_dim)."""
        return self.encode(crops, bboxes, views, with_fusion=False)[0]

    def encode(
        self, crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor, with_fusion: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The tokens (M, embed_dim) and two stages under them, for the matching loss (`Policy._match_loss`): the
        crop ViT's appearance features (M, vit_width) and the fusion MLP's outputs (M, embed_dim), which are VIMA's
        token before the position path adds where the object stands (None unless `with_fusion`: `forward` skips
        gathering them)."""
        appearance = self.vit(crops)
        where = bboxes.float() / self.bbox_scale
        parts = []
        for v, (bbox_mlp, fusion) in enumerate(zip(self.bbox_mlp, self.fusion)):
            idx = (views == v).nonzero(as_tuple=True)[0]
            fused = fusion(torch.cat([appearance[idx], bbox_mlp(where[idx])], dim=-1))
            token = fused if self.position is None else fused.float() + self._position(v, where[idx])
            parts.append((idx, token, fused))
        out = parts[0][1].new_empty(views.shape[0], self.embed_dim)
        fusion_out = parts[0][2].new_empty(views.shape[0], self.embed_dim) if with_fusion else None
        for idx, token, fused in parts:  # every entry has exactly one view, so every row is written
            out[idx] = token
            if fusion_out is not None:
                fusion_out[idx] = fused
        return out, appearance, fusion_out

    def _position(self, view: int, where: torch.Tensor) -> torch.Tensor:
        """Fourier features of the normalised (fp32) box -> embed_dim, in fp32 even under bf16 autocast (the point of
        this path is sub-percent precision of the box)."""
        with torch.autocast(device_type=where.device.type, enabled=False):
            z = where[..., None] * self.freqs
            return self.position[view](torch.cat([where, z.sin().flatten(-2), z.cos().flatten(-2)], -1))


def encode_valid(
    encoder: ObjectEncoder, crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """Encode the entries of an arbitrary layout (*S, 3, 32, 32) where `valid` (*S) is True; zeros elsewhere.
    Flattens once and runs the encoder a single time over just the valid entries."""
    idx, flat = _flatten(crops, bboxes, views, valid)
    return _unflatten(encoder(*flat), idx, valid.shape)


def encode_valid_crops(vit: CropViT, crops: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """A crop ViT's features (*S, width) of the entries of (*S, 3, 32, 32) where `valid` (*S) is True; zeros
    elsewhere (boxes and views play no part: the turn head's own ViT reads pictures only)."""
    idx = valid.reshape(-1).nonzero(as_tuple=True)[0]
    return _unflatten(vit(crops.reshape(-1, *crops.shape[-3:])[idx]), idx, valid.shape)


def encode_valid_parts(
    encoder: ObjectEncoder, crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`encode_valid`'s tokens and the two stages under them (`ObjectEncoder.encode`), each (*S, width)."""
    idx, flat = _flatten(crops, bboxes, views, valid)
    token, appearance, fused = (_unflatten(part, idx, valid.shape) for part in encoder.encode(*flat))
    return token, appearance, fused


def _flatten(
    crops: torch.Tensor, bboxes: torch.Tensor, views: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    idx = valid.reshape(-1).nonzero(as_tuple=True)[0]
    flat_views = views.expand(valid.shape).reshape(-1)[idx]
    return idx, (crops.reshape(-1, *crops.shape[-3:])[idx], bboxes.reshape(-1, 4)[idx], flat_views)


def _unflatten(part: torch.Tensor, idx: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    out = part.new_zeros(shape.numel(), part.shape[-1]).index_copy(0, idx, part)
    return out.view(*shape, part.shape[-1])
