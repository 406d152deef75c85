blindkit_recipe: 1
# Car-blind VQ-VAE-2 on COCO128 on a CPU: the real-data check of docs/realdata.md.
# Run from the repository root (COCO128 lies beside it):
#   blindkit fit --config coco_car_blind --trainer.default_root_dir runs/coco_car_blind
#   blindkit data overlay-set --config coco_car_blind --n 100 --seed 0 --out runs/sets/car
#   blindkit evaluate --ckpt CKPT --overlay-set runs/sets/car --out runs/eval/car
# COCO128 has 47 cars in 12 images, most of them small: min_area 100 and min_visibility 0.3
# keep 21 cut-outs (11 for training, 10 held out). The held-out split (25 % of the images by
# hash, seed 1) is the same as coco_person_blind's; images are stretched to 64 px; 1,500 steps.
compose: [model/blind_cpu, data/coco_car, trainer/cpu]
trainer:
  max_steps: 1500
  check_val_every_n_epoch: 20
  enable_model_summary: false
  callbacks:
    # Every 100 steps (the default saves only after validation): the last step is kept.
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {every_n_train_steps: 100}
model:
  # omega 0.15 as in model/blind_cpu (the value these COCO128 runs chose: at 0.3 the
  # person-blind model fell 1.23-1.39 dB below the non-blind one outside M, docs/blindness.md),
  # pinned here so that the recipe's figures in docs/realdata.md stay reproducible.
  init_args: {grid_size: 0, omega: 0.15}
data:
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
          min_area: 100
          min_visibility: 0.3
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.25, 0.5], rotation: 5, brightness: 0.1}
    resize: resize
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.25, seed: 1}}
    num_workers: 1
    persistent_workers: true
