description: MIDAS w/o Pretrain — fine-tuning only, same data, fine-tuning steps and seed
paper_row: MIDAS w/o Pretrain
overrides: [pretrain.enabled=false]
