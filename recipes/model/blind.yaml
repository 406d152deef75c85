blindkit_recipe: 1
# The car/person-blind Siamese VQ-VAE-2 of §III-A at the paper's network size (for a GPU).
# L = L_VQ + omega (L_l + gamma_o L_o), eq. (8), with the defaults that docs/blindness.md
# measured: L_l as code agreement, L_o per image pixel, omega 0.15, off for the first quarter of the
# run and ramped over the second. model/blind_paper is the paper's exact form.
#   blindkit fit --config model/blind --config data/coco_person --config trainer/gpu
model:
  class_path: blind
  init_args:
    net:
      class_path: vqvae2
      init_args: {channels: 128, res_blocks: 2, res_channels: 32, embed_dim: 64, num_codes: 512}
    gamma_q: 1.0
    gamma_o: 1.0
    omega: 0.15
    latent_loss: code
    overlay_area: image
    omega_warmup: 0.25
    omega_ramp: 0.25
    codebook_update_from: clean
