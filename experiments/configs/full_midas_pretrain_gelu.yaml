description: Full suite — MIDAS w/ Pretrain with GELU in the object encoder's MLPs (policy.object_activation=gelu); the same data, steps and evaluation as full_midas_pretrain, whose ReLU fusion MLP died
paper_row: MIDAS w/ Pretrain
scale: full
overrides: [policy.object_activation=gelu]
