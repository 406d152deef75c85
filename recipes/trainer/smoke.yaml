blindkit_recipe: 1
# Two steps on the CPU, nothing written: does a recipe run at all?
#   blindkit fit --config MY_RECIPE --config trainer/smoke
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  max_steps: 2
  limit_val_batches: 1
  num_sanity_val_steps: 0
  logger: false
  enable_checkpointing: false
  enable_progress_bar: false
  enable_model_summary: false
