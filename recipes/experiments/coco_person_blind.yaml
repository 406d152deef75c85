blindkit_recipe: 1
# Person-blind VQ-VAE-2 on COCO128 on a CPU: the real-data check of docs/realdata.md.
# Run from the repository root (COCO128 lies beside it):
#   blindkit fit --config coco_person_blind --trainer.default_root_dir runs/coco_person_blind
#   blindkit data overlay-set --config coco_person_blind --n 100 --seed 0 --out runs/sets/person
#   blindkit evaluate --ckpt CKPT --overlay-set runs/sets/person --out runs/eval/person
# The CPU model, COCO person data and CPU trainer (1,500 steps), with a larger held-out
# split (25 % of the images by hash, seed 1, the same images as coco_car_blind) so that the
# overlay set, made from held-out images only, has some variety; images are stretched to
# 64 px (no letterbox bands for inpainting to fill trivially). The non-blind baseline: this
# recipe with --model vqvae.
compose: [model/blind_cpu, data/coco_person, trainer/cpu]
trainer:
  max_steps: 1500
  check_val_every_n_epoch: 50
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
    resize: resize
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.25, seed: 1}}
    num_workers: 1
    persistent_workers: true
