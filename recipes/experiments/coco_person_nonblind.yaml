blindkit_recipe: 1
# The non-blind twin of coco_person_blind: that recipe (data, split, resizing, steps, seed,
# network) with only the model swapped for the VQ-VAE-2 without Siamese terms (the same as
# `blindkit fit --config coco_person_blind --model vqvae`). A test compares the two composed
# configurations key by key.
#   blindkit fit --config coco_person_nonblind
compose: [experiments/coco_person_blind, model/nonblind_cpu]
