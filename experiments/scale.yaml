# The one CPU-sized scale every experiment shares: same data, same step counts, same seeds, same evaluation.
# Sized so one run (pretrain + fine-tune + 100 evaluation episodes per task) fits in well under an hour on a
# 2-core CPU. Change it here to scale every row up together (e.g. policy: 92M and the paper's step counts on GPUs).
data:
  partition: train
  tasks: [visual_manipulation, rotate, rearrange]
  episodes_per_task: 1000
  workers: 2
train:
  seed: 0
  precision: auto  # bf16 on GPUs and AMX CPUs (where the committed rows were trained), fp32 on CPUs without fast bf16
  policy: 2M
  # Mixed-task batches: the rows committed under experiments/results were trained this way; keep it so every
  # row shares one recipe ("task" grouping, the library default, trains the same steps 2-3x faster).
  data: {workers: 0, val_fraction: 0.05, batch_grouping: none, cache_gb: 1}
  optim: {batch_size: 16, lr: 3.0e-4, min_lr: 1.0e-6, warmup_fraction: 0.05}
  pretrain: {steps: 1500}
  finetune: {steps: 3000}
  log: {log_every: 20, eval_every: 250, val_batches: 4, checkpoint_every: 500, keep_last: 1, progress: true}
eval:
  partition: L1
  episodes_per_task: 100
  workers: 2
  videos_per_task: 1
