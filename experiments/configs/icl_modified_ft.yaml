description: In-context suite — train without twist/follow_order, augmentation, two-step pretraining, Modified FT
paper_row: ICL MIDAS
suite: icl
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true, finetune.modified_ft_prob=0.5]
