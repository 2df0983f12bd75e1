# The full-suite scale: one policy per row on all 13 VIMA-Bench training tasks, measured on every task of every
# level (L1-L4, 42 task-levels), as the paper's Table 1. Rows: experiments/configs/full_*.yaml (`scale: full`).
# The recipe is sized by the CPU budget, not yet by a sweep: 2000 demonstrations per task (26K, ~20 min to
# generate on 2 cores) and 2500 + 7500 steps at batch 16 (~6 epochs; the 3-task rows over-fitted at ~16 epochs of
# 1000 per task), about 70 min of fp32 training on the 2-core AVX2 CPU (docs/training.md). The recipe sweep that
# followed (experiments/sweep.yaml) found steps to be the lever there; experiments/long.yaml doubled them and gained
# nothing (docs/results-history.md, "Twice the steps"); the matched prompt context did (full_midas_pretrain_inject: L1 74.2 ->
# 80.8), and that row is the release. The paper's configuration stays runnable as full_midas_pretrain and its rows.
# Runs take hours, so data and run folders live outside the work tree, in <store>/full/ (data/<hash>/, runs/<name>/);
# MIDAS_EXPERIMENT_STORE replaces the store base. `midas experiment run NAME` resumes data, training stages and
# finished evaluation jobs from there; results still land in experiments/results/NAME/.
store: ~/.cache/midas/experiments
data:
  partition: train
  tasks: [visual_manipulation, scene_understanding, rotate, rearrange, rearrange_then_restore, novel_adj, novel_noun,
          twist, follow_order, sweep_without_exceeding, same_shape, manipulate_old_neighbor, pick_in_order_then_restore]
  episodes_per_task: 2000
  workers: 2
train:
  seed: 0
  precision: auto  # bf16 on GPUs and AMX CPUs (where the committed rows were trained), fp32 on CPUs without fast bf16
  allocator: jemalloc  # 1.4x the steps/s over a whole row on 2 cores, same values (docs/training.md); else the system heap
  policy: 2M
  data: {workers: 0, val_fraction: 0.02, batch_grouping: task, cache_gb: 4}  # the 25K decoded samples: ~2 GB
  optim: {batch_size: 16, lr: 3.0e-4, min_lr: 1.0e-6, warmup_fraction: 0.02}
  pretrain: {steps: 2500}
  finetune: {steps: 7500}
  log: {log_every: 50, eval_every: 1000, val_batches: 8, checkpoint_every: 1000, keep_last: 2, progress: true}
eval:
  partition: all
  tasks: all  # every task of every level, L4's held-out tasks included
  episodes_per_task: 100
  workers: 2
  videos_per_task: 1
# `midas experiment report` draws these beside the tables (the paper's Fig. 8), each from rows of one scene and
# rules revision: x is the policy's parameters without the prompt LM, or the share of the 26K demonstrations.
curves:
  model_size:
    title: Model size (Fig. 8), MIDAS w/ Pretrain, same data and steps
    x_label: parameters, millions (prompt LM not counted)
    rows: {full_midas_pretrain: 2, full_size_4M: 4, full_size_9M: 9}
  data_size:
    title: Data size (Fig. 8), MIDAS w/ Pretrain, same steps
    x_label: share of the 26K demonstrations (%)
    rows: {full_data_10: 10, full_data_50: 50, full_midas_pretrain: 100}
