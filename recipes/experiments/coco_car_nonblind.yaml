blindkit_recipe: 1
# The non-blind twin of coco_car_blind: that recipe (data, split, resizing, steps, seed,
# network) with only the model swapped for the VQ-VAE-2 without Siamese terms. A test compares
# the two composed configurations key by key.
#   blindkit fit --config coco_car_nonblind
compose: [experiments/coco_car_blind, model/nonblind_cpu]
