blindkit_recipe: 1
# Cross-floor validation (§IV-A, Table I): a head on a frozen encoder trained on floor 2 of
# D1T1 and validated on floor 1 of D1T1, D1T2 and D2T1 (structurally identical floors, other
# cars). Data and encoders: `blindkit experiment carpark --out runs/carpark`.
#   blindkit fit --config carpark_crossfloor
#   blindkit fit --config carpark_crossfloor --model.init_args.encoder runs/carpark/encoders/nonblind.ckpt
compose: [carpark_pose]
trainer:
  max_epochs: 100
model:
  init_args:
    lr_step: 33
data:
  class_path: carpark-poses
  init_args:
    root: runs/carpark/data/crossfloor
    train: [D1T1/centre]
    val: [D1T1/centre, D1T2/centre, D2T1/centre]
    train_floors: [2]
    eval_floors: [1]
    batch_size: 32
