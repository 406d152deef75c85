blindkit_recipe: 1
# One GPU, bf16-mixed where it has bf16 units (precision auto), 30,000 steps (the paper's scale). More GPUs: trainer/ddp.
seed_everything: 0
trainer:
  accelerator: gpu
  devices: 1
  precision: auto
  max_steps: 30000
  log_every_n_steps: 50
  limit_val_batches: 8
