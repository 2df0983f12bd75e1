description: Full suite — VIMA, encoder-decoder with cross-attention to the prompt, independent action heads
paper_row: VIMA
scale: full
overrides: [pretrain.enabled=false, policy.variant=vima]
