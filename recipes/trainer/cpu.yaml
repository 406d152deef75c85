blindkit_recipe: 1
# One CPU, 2,000 steps, a checkpoint at the end (lightning_logs/ under the working directory).
# precision auto (blindkit.precision): bf16-mixed on CPUs with AMX/AVX512-BF16, several times
# faster than fp32 there; 32-true elsewhere, where bf16 is emulated (14x slower on an AVX2 EPYC).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  precision: auto
  max_steps: 2000
  log_every_n_steps: 20
  limit_val_batches: 4
  num_sanity_val_steps: 0
