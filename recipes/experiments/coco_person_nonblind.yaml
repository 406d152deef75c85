blindkit_recipe: 1
# The non-blind baseline for person blindness: the same network, data and steps as a
# person-blind run, trained without the Siamese terms (score both with `blindkit evaluate`).
#   blindkit fit --config coco_person_nonblind
compose: [model/nonblind_cpu, data/coco_person, trainer/cpu]
