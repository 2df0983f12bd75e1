# The long full-suite scale: the recipe the sweep chose (experiments/sweep.yaml, docs/results-history.md "The recipe
# sweep"). On the four tasks the full-suite release fails, doubling the steps lifted L1 by 8 points (beyond noise)
# and validation loss from 1.70 to 1.25, with no train/validation gap, while 2.5x the demonstrations at the same
# steps changed nothing. So this scale doubles the full suite's steps (5000 inverse-dynamics + 15000 fine-tuning
# at batch 16) and adds demonstrations only to keep the passes over them near the full suite's (3000 per task,
# 39K: ~6 passes against ~4.7), everything else as experiments/full.yaml. About 2 h of fp32 training (measured: 36 + 90 min) on the 2-core
# AVX2 CPU, so it spans sessions: data and run folders live in <store>/long/ and `midas experiment run` resumes
# them. Its data folder extends the full suite's (same seeds, chunk by chunk): `cp -al` of the full suite's
# 2000-per-task folder into this one's saves generating the first 26K again (docs/results.md says how).
# Measured (2026-12-18, code 2748472): L1 73.9, L2 73.9, L3 73.2, L4 28.5 against the full suite's 74.2, 74.2, 72.9,
# 29.2, nothing beyond noise: steps stopped paying past ~580 per task (docs/results-history.md, "Twice the steps").
store: ~/.cache/midas/experiments
data:
  partition: train
  tasks: [visual_manipulation, scene_understanding, rotate, rearrange, rearrange_then_restore, novel_adj, novel_noun,
          twist, follow_order, sweep_without_exceeding, same_shape, manipulate_old_neighbor, pick_in_order_then_restore]
  episodes_per_task: 3000
  workers: 2
train:
  seed: 0
  precision: auto
  policy: 2M
  data: {workers: 0, val_fraction: 0.02, batch_grouping: task, cache_gb: 4}  # 38K decoded samples: ~3.2 GB
  optim: {batch_size: 16, lr: 3.0e-4, min_lr: 1.0e-6, warmup_fraction: 0.02}
  pretrain: {steps: 5000}
  finetune: {steps: 15000}
  log: {log_every: 50, eval_every: 1000, val_batches: 8, checkpoint_every: 1000, keep_last: 2, progress: true}
eval:
  partition: all
  tasks: all
  episodes_per_task: 100
  workers: 2
  videos_per_task: 1
