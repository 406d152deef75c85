blindkit_recipe: 1
# The non-blind baseline at the CPU size of model/blind_cpu (the fair comparison).
model:
  class_path: vqvae
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 64, res_blocks: 2, res_channels: 32, embed_dim: 32, num_codes: 256}
    gamma_q: 1.0
