description: Full suite — MIDAS w/o Pretrain, fine-tuning only, same data, fine-tuning steps, seed and evaluation
paper_row: MIDAS w/o Pretrain
scale: full
overrides: [pretrain.enabled=false]
