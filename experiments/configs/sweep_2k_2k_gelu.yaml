description: Recipe sweep — sweep_2k_2k with GELU in the object encoder's MLPs (policy.object_activation=gelu), whose ReLU fusion MLP died in every earlier row
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy.object_activation=gelu]
