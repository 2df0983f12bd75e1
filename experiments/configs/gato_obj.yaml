description: Gato OBJ — decoder-only over object tokens, independent action heads, no residual connection
paper_row: Gato OBJ
overrides: [pretrain.enabled=false, policy.variant=gato_obj]
