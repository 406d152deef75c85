blindkit_recipe: 1
# The main job's recipe: a car-blind VQ-VAE-2 on the car-park simulator's pretraining split,
# read back from its COCO file like real data: cars cut out of the frames with cars, pasted
# onto the car-free frames (clean/, images without annotations in the same file); the frames
# with cars also serve as natural images (L_r outside their car masks).
#
#   blindkit experiment quickstart --out runs/quickstart   # renders the data, then runs this
#   blindkit fit --config quickstart                       # this recipe alone, once the data exists
#
# The CPU model and trainer (64 px, bf16-mixed: several times faster than fp32 for convs on
# this CPU) with 1,000 steps of 16 backgrounds + 4 natural frames. The data paths are those
# `blindkit experiment quickstart --out runs/quickstart` writes; the experiment passes its own
# when --out differs. The non-blind baseline is this recipe with `--model vqvae`.
compose: [model/blind_cpu, trainer/cpu]
trainer:
  max_steps: 1000
  limit_val_batches: 2
  check_val_every_n_epoch: 5
  enable_model_summary: false
  callbacks:
    # Save at the end of every training epoch, so the run's last step is what is kept (the
    # default saves after validation, which runs only every fifth epoch here).
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {save_on_train_epoch_end: true}
model:
  init_args: {grid_size: 0}
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: runs/quickstart/data/train/pretrain/instances.json
          image_dir: runs/quickstart/data/train/pretrain
          min_area: 64
          min_visibility: 0.5
          name: carpark
    class_set: {class_path: car}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.25, 0.6], rotation: 5, translate: 0.8}
    image_size: 64
    batch_size: 16
    natural_ratio: 0.25
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.05}}
    cutout_size: 64
