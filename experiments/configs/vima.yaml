description: VIMA — encoder-decoder with cross-attention to the prompt, independent action heads
paper_row: VIMA
overrides: [pretrain.enabled=false, policy.variant=vima]
