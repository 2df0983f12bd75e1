description: MIDAS w/ Masked Pretrain — BERT-style pretraining (sees all future observations) instead of causal
paper_row: MIDAS w/ Masked Pretrain
overrides: [pretrain.objective=masked]
