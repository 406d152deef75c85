blindkit_recipe: 1
# The paper's exact objective, eq. (8) as written: L1 between the quantised latents (eq. 5),
# L_o normalised by the mask's area, omega from the first step. Merge it after another model
# recipe to switch any blind recipe back (docs/blindness.md shows how it collapses):
#   blindkit fit --config coco_person_blind --config model/blind_paper
model:
  class_path: blind
  init_args:
    omega: 1.0
    latent_loss: l1
    latent_space: quantized
    overlay_area: mask
    omega_warmup: 0.0
    omega_ramp: 0.0
