blindkit_recipe: 1
# Car-blind VQ-VAE-2 on every local COCO set (data/coco_all_car) on a CPU, the recipe of
# docs/realdata.md's learning curve. Its non-blind twin is coco_all_car_nonblind: this recipe
# with only the model changed.
#   blindkit fit --config coco_all_car_blind --trainer.default_root_dir runs/coco_all_car_blind
#   blindkit data overlay-set --config coco_all_car_blind --n 400 --seed 0 --out runs/sets/car
#   blindkit evaluate --ckpt CKPT --overlay-set runs/sets/car --baseline-ckpt NONBLIND_CKPT --out runs/eval/car
compose: [model/blind_cpu, data/coco_all_car, trainer/cpu]
trainer:
  max_steps: 1500
  check_val_every_n_epoch: 50
  enable_model_summary: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {every_n_train_steps: 100}
model:
  init_args: {grid_size: 0, omega: 0.15}
data:
  init_args:
    num_workers: 1
    persistent_workers: true
