description: In-context suite without Modified FT (ablation)
paper_row: ICL w/o Modified FT
suite: icl
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true, pretrain.two_step_steps=1500]
# The edited T9/T11 test prompts are Follow Motion prompts, so the suite trains on Follow Motion (T10) too; twist
# and follow_order are never generated (held out, as exclude_tasks also states).
data: {tasks: [visual_manipulation, rotate, rearrange, follow_motion]}
