# The demo's scale (`midas demo`, `make demo`): the catalogue's pipeline at a laptop's budget, so the whole demo fits
# 15 minutes on 2 cores (8.7-11.8 min measured, README). Packaged with midas, so `midas demo` works outside a
# checkout; its folders are under --out (data/, run/, eval/midas/), not in a store.
#
# The two cheapest tasks to train. A follow_order batch costs about twice a visual_manipulation or rotate one
# (docs/training.md); with it as a third task, 150 + 2250 steps took 16 of the demo's 20.2 minutes (T1 96, T3 94,
# follow_order 28). Fewer steps do not do: the policy learns between 1350 and 2400, and a 3.3x higher learning rate
# learned less, not faster (docs/results.md). Every task, follow_order among them, is in the released checkpoint's
# table beside the demo's own policy.
data:
  partition: train
  tasks: &tasks [visual_manipulation, rotate]
  episodes_per_task: 1000
  workers: 2
train:
  seed: 0
  precision: auto
  policy: 2M
  data: {tasks: *tasks, val_fraction: 0.05, workers: 0, cache_gb: 1.0}
  optim: {lr: 3.0e-4, min_lr: 1.0e-6, batch_size: 16, warmup_fraction: 0.1}
  pretrain: {steps: 150}
  finetune: {steps: 2250}
  log: {log_every: 10, eval_every: 50, val_batches: 2, checkpoint_every: 100, keep_last: 1}
eval:
  partition: L1
  episodes_per_task: 50
  workers: 2
  videos_per_task: 2  # the trained policy's; the random and oracle floors record none
