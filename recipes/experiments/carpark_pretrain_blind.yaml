blindkit_recipe: 1
# Car-park pretraining (§IV-A): a car-blind encoder on the simulator's pretraining split.
# The checkpoint is the frozen encoder of experiments/carpark_pose.
#   blindkit data carpark --out runs/carpark/data --pretrain 2400 --runs D1T1,D1T2,D2T1
#   blindkit fit --config carpark_pretrain_blind
compose: [model/blind_cpu, data/carpark_pretrain, trainer/cpu]
