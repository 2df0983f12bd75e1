description: In-context suite, pretraining only (no fine-tuning)
paper_row: ICL pretrain only
suite: icl
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true, finetune.enabled=false]
