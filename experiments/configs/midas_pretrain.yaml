description: MIDAS w/ Pretrain — inverse-dynamics pretraining, then multi-task fine-tuning (the paper's method)
paper_row: MIDAS w/ Pretrain
overrides: []
