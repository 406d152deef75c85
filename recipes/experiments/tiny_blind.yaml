blindkit_recipe: 1
# A few CPU steps on generated shapes: the smallest end-to-end blinding run.
seed_everything: 0
trainer:
  max_steps: 4
  accelerator: cpu
  devices: 1
  logger: false
  enable_progress_bar: false
  limit_val_batches: 1
model:
  class_path: blind
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 32, res_channels: 8, embed_dim: 16, num_codes: 32}
data:
  class_path: synthetic-shapes
  init_args: {size: 32, train_length: 32, val_length: 8, batch_size: 8}
