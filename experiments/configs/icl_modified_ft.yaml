description: In-context suite — train without twist/follow_order, augmentation, two-step pretraining, Modified FT
paper_row: ICL MIDAS
suite: icl
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true, pretrain.two_step_steps=1500, finetune.modified_ft_prob=0.5]
# The edited T9/T11 test prompts are Follow Motion prompts, so the suite trains on Follow Motion (T10) too; twist
# and follow_order are never generated (held out, as exclude_tasks also states).
data: {tasks: [visual_manipulation, rotate, rearrange, follow_motion]}
