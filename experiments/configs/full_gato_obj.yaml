description: Full suite — Gato OBJ, decoder-only over object tokens, independent action heads, no residual connection
paper_row: Gato OBJ
scale: full
overrides: [pretrain.enabled=false, policy.variant=gato_obj]
