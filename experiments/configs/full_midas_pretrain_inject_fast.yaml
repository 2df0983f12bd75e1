description: Full suite — the released recipe without the backward through the frozen LM (policy.lm_input_grad=false), for issue 39's from-nothing run in 75 minutes
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 39's speed lever, beside full_midas_pretrain_inject (its only difference: policy.lm_input_grad). The frozen
# LM's backward to its inputs is 56% of the 2M step's FLOPs; without it the object tokens learn from the prompt only
# through the residual connection, a change of the method, so the row measures what it costs in success. Run from an
# empty store (MIDAS_EXPERIMENT_STORE), its command.txt is the recipe's wall time from nothing, data included.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true,
            policy.lm_input_grad=false]
