description: In-context suite without Modified FT (ablation)
paper_row: ICL w/o Modified FT
suite: icl
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true]
