description: Recipe sweep — sweep_2k_4k (twice the steps) with GELU in the object encoder's MLPs (policy.object_activation=gelu)
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, pretrain.steps=1000, finetune.steps=3000, policy.object_activation=gelu]
