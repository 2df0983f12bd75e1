"""`python -m midas.policy`: print every preset's parameter count (without the prompt LM).

Here rather than in config.py because counting builds models, and the config must stay pure data that data
workers and the trainer's config parser can import without the model."""

from __future__ import annotations

from midas.policy.config import PRESETS, PolicyConfig
from midas.policy.model import Policy, count_parameters


def preset_table() -> list[tuple[str, PolicyConfig, int, int]]:
    """(label, config, parameters without the prompt LM, decoder-only parameters) for every preset.

    Builds each model with the prompt LM's architecture only (counts need shapes, not weights), so this is fast
    and works offline."""
    rows = []
    for label, cfg in PRESETS.items():
        policy = Policy(cfg, load_lm=False)
        rows.append((label, cfg, count_parameters(policy), count_parameters(policy.decoder)))
    return rows


def main() -> None:
    print(f"{'preset':>6} {'E':>4} {'L':>3} {'H':>3} {'ViT w/L':>8} {'params w/o LM':>14} {'decoder':>12}")
    for label, cfg, total, decoder in preset_table():
        print(
            f"{label:>6} {cfg.embed_dim:>4} {cfg.n_layers:>3} {cfg.n_heads:>3} "
            f"{cfg.vit_width:>4}/{cfg.vit_layers:<3} {total / 1e6:>13.2f}M {decoder / 1e6:>11.2f}M"
        )


if __name__ == "__main__":
    main()
