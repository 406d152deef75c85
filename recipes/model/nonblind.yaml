blindkit_recipe: 1
# The paper's "Non-Blind" baseline: the same VQ-VAE-2 trained on the same pixels (x_c, x_c'
# and natural images, all reconstructed in full), without the Siamese terms. Paper size.
model:
  class_path: vqvae
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 128, res_blocks: 2, res_channels: 32, embed_dim: 64, num_codes: 512}
    gamma_q: 1.0
