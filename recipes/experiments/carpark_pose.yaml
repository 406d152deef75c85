blindkit_recipe: 1
# Pose regression on a frozen encoder (§IV-A, Tables II/III): train on D1T2, test on D1T1 and
# D2T1 (other cars, another day). The encoder is the car-blind checkpoint of
# `blindkit experiment carpark --out runs/carpark` (or of carpark_pretrain_blind).
#   blindkit fit --config carpark_pose
#   blindkit fit --config carpark_pose --model.init_args.encoder runs/carpark/encoders/nonblind.ckpt
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 40
  log_every_n_steps: 10
  num_sanity_val_steps: 0
model:
  class_path: pose-regression
  init_args:
    encoder: runs/carpark/encoders/blind.ckpt
    image_size: 64
    lr: 0.0003
    lr_step: 15
    cache_latents: true
data:
  class_path: carpark-poses
  init_args:
    root: runs/carpark/data/crossrun
    train: [D1T2/centre]
    val: [D1T1/centre, D2T1/centre]
    batch_size: 32
