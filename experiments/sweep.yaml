# The recipe sweep of issue 14 (item 2): demonstrations per task x training steps, measured before the next long
# full-suite run. It trains on the four training tasks the paper-configuration full-suite row fails (L1: T5 31, T9
# 13, T16 38, T17 8), which are what stands between its L1 74.2 and the goal of 80, and asks which lever moves them: more
# demonstrations (2000 vs 5000 per task, the rows' data.max_trajectories keeps a seed-major prefix, so every task
# keeps its share) or more steps (2000 vs 4000, pretraining a quarter of them). Per task the short rows train 375
# fine-tuning steps and the long ones 750, around the ~577 each task got in the full-suite row (7500 / 13).
# sweep_2k_2k_9M asks the same of size: their failures are grounding the prompt's objects among several similar ones
# (benchmarks/pick_roles.py), which the 2M preset's small crop encoder may limit. Everything else is the full-suite
# recipe (experiments/full.yaml). One seed per point: at 400 episodes per row a difference of ~10 points is beyond
# noise.
store: ~/.cache/midas/experiments
data:
  partition: train
  tasks: [rearrange_then_restore, twist, manipulate_old_neighbor, pick_in_order_then_restore]
  episodes_per_task: 5000
  workers: 2
train:
  seed: 0
  precision: auto
  policy: 2M
  data: {workers: 0, val_fraction: 0.02, batch_grouping: task, cache_gb: 4}
  optim: {batch_size: 16, lr: 3.0e-4, min_lr: 1.0e-6, warmup_fraction: 0.02}
  pretrain: {steps: 500}
  finetune: {steps: 1500}
  log: {log_every: 50, eval_every: 250, val_batches: 8, checkpoint_every: 250, keep_last: 2, progress: true}
eval:
  partition: L1
  episodes_per_task: 100
  workers: 2
  videos_per_task: 0
