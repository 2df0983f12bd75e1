# A laptop-sized MIDAS run: inverse-dynamics pretraining then multi-task fine-tuning (docs/training.md).
# Generate its data first:  midas data generate --out data/train --partition train --tasks all --episodes-per-task 1000
out: runs/laptop
seed: 0
precision: auto              # bf16 where it is fast (GPU, AMX CPUs), else fp32
data: {path: data/train, workers: 1, val_fraction: 0.05}
policy: 2M                    # a preset name, or {preset: 2M, variant: vima, ...}
optim: {batch_size: 32, grad_accum: 1}
pretrain: {steps: 2000}
finetune: {steps: 1000}
log: {eval_every: 200, checkpoint_every: 500}
