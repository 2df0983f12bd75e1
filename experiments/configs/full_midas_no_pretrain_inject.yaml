description: Full suite — MIDAS w/o Pretrain with the release's switches (policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true), fine-tuning only, so the pretraining comparison holds at the released recipe
paper_row: null
scale: full
overrides: [pretrain.enabled=false, policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
