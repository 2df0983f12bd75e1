description: Full suite — MIDAS w/ Masked Pretrain, BERT-style pretraining (sees all future observations) instead of causal
paper_row: MIDAS w/ Masked Pretrain
scale: full
overrides: [pretrain.objective=masked]
