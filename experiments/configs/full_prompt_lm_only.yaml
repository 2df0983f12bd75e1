description: Full suite — prompt-encoder ablation (Fig. 7), the LM alone without the residual connection, otherwise MIDAS w/ Pretrain
paper_row: null
scale: full
overrides: [policy.residual_connection=false]
