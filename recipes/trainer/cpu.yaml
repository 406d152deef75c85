blindkit_recipe: 1
# One CPU, bf16-mixed (several times faster than fp32 for convolutions on AMX CPUs), 2,000
# steps, a checkpoint at the end (lightning_logs/ under the working directory).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  precision: bf16-mixed
  max_steps: 2000
  log_every_n_steps: 20
  limit_val_batches: 4
  num_sanity_val_steps: 0
