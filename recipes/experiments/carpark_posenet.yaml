blindkit_recipe: 1
# The PoseNet baseline (Kendall et al.): a ResNet trained end to end on the same frames as
# carpark_pose (from scratch; no pretrained weights are downloaded).
#   blindkit fit --config carpark_posenet
compose: [carpark_pose]
model:
  class_path: posenet
  init_args:
    backbone:
      class_path: blindkit.downstream.ResNetBackbone
      init_args: {widths: [16, 32, 64, 128], blocks: [2, 2, 2, 2]}
    hidden: 256
    lr: 0.0003
    lr_step: 15
