description: Full-suite in-context suite — without Modified FT (ablation)
paper_row: ICL w/o Modified FT
scale: full
suite: icl,new
# The paper's in-context suite (Sec. 5) at full scale: twist and follow_order are held out of the 13 training tasks
# (11 trained; follow_motion is an L4 task, never trained, as in the paper), evaluated on T9/T10/T11 with the edited
# prompts and on T18-T21, 100 episodes each. Two-step pretraining re-pretrains for as many steps as the first stage
# (2500), as the shared-scale ICL rows do. Unlike those rows (which also train follow_motion), T10 is unseen here.
overrides: ['data.exclude_tasks=[twist, follow_order]', pretrain.augment=true, pretrain.two_step=true, pretrain.two_step_steps=2500]
data: {tasks: [visual_manipulation, scene_understanding, rotate, rearrange, rearrange_then_restore, novel_adj, novel_noun, sweep_without_exceeding, same_shape, manipulate_old_neighbor, pick_in_order_then_restore]}
