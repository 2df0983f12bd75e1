description: Prompt-encoder ablation — LM alone (no residual connection), otherwise MIDAS w/ Pretrain
paper_row: null
overrides: [policy.residual_connection=false]
