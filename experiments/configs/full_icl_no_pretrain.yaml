description: Full-suite in-context suite — without pretraining (Modified FT kept)
paper_row: ICL w/o Pretrain
scale: full
suite: icl,new
# The paper's in-context suite (Sec. 5) at full scale: twist and follow_order are held out of the 13 training tasks
# (11 trained; follow_motion is an L4 task, never trained, as in the paper), evaluated on T9/T10/T11 with the edited
# prompts and on T18-T21, 100 episodes each. Two-step pretraining re-pretrains for as many steps as the first stage
# (2500), as the shared-scale ICL rows do. Unlike those rows (which also train follow_motion), T10 is unseen here.
# The 11 tasks are read from the full suite's 26K store (data.exclude_tasks): a task's trajectories do not depend on
# which other tasks a store holds (fixed seed ranges per unit), so a separate 11-task store would repeat 22K of them.
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.enabled=false, finetune.modified_ft_prob=0.5]
