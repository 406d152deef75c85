blindkit_recipe: 1
# The quickstart at its `tiny` preset (blindkit experiment quickstart --preset tiny): every
# stage in seconds, for the tests. recipes/quickstart.yaml with 4 steps of a 16-channel
# network on 32 px frames, batches of 4. The experiment adds the paths of the split it
# rendered (data.init_args.sources) and the seed.
compose: [quickstart]
trainer:
  max_steps: 4
  limit_val_batches: 1
  check_val_every_n_epoch: 1
  enable_progress_bar: false
model:
  class_path: blind
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 16, res_blocks: 1, res_channels: 8, embed_dim: 8, num_codes: 16}
data:
  class_path: blind-pairs
  init_args: {image_size: 32, batch_size: 4, cutout_size: 32}
