blindkit_recipe: 1
# Car-park pretraining of the non-blind baseline: carpark_pretrain_blind without the Siamese terms.
#   blindkit fit --config carpark_pretrain_nonblind
compose: [model/nonblind_cpu, data/carpark_pretrain, trainer/cpu]
