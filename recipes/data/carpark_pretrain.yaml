blindkit_recipe: 1
# The car-park simulator's pretraining split, read back as real data: cars cut out of the
# frames with cars (COCO instances of pretrain/overlay), pasted onto the car-free frames.
# Write it with `blindkit data carpark --out runs/carpark/data --pretrain 2400` (or run
# `blindkit experiment carpark --out runs/carpark`, which writes the same folder).
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: runs/carpark/data/pretrain/instances.json
          image_dir: runs/carpark/data/pretrain
          min_area: 64
          min_visibility: 0.5
          name: carpark
      - class_path: image-folder
        init_args: {root: runs/carpark/data/pretrain/clean, name: carpark-clean}
    class_set: {class_path: car}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.25, 0.6], rotation: 5, translate: 0.8}
    image_size: 64
    batch_size: 16
    natural_ratio: 0.25
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.05}}
