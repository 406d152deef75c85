blindkit_recipe: 1
# The blind Siamese VQ-VAE-2 sized for a CPU (64 channels, 256 codes per level; 64 px input),
# with the objective docs/blindness.md measured (code-agreement L_l, L_o per image pixel,
# omega 0.15, off for the first quarter of the run and ramped over the second).
#   blindkit fit --config model/blind_cpu --config data/coco_person --config trainer/cpu
model:
  class_path: blind
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 64, res_blocks: 2, res_channels: 32, embed_dim: 32, num_codes: 256}
    gamma_q: 1.0
    gamma_o: 1.0
    omega: 0.15
    latent_loss: code
    overlay_area: image
    omega_warmup: 0.25
    omega_ramp: 0.25
