blindkit_recipe: 1
# Person-blind pairs from COCO instances (§III-B): backgrounds are the images without any
# person (crowd regions count), cut-outs the visible non-crowd persons of the others.
# Paths are relative to the repository root; point them at your COCO copy.
# Combine with a model/trainer recipe:
#   blindkit fit --config experiments/tiny_blind --config data/coco_person
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
          min_area: 400
          min_visibility: 0.6
    class_set: {class_path: person}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.3, 0.7], rotation: 10, brightness: 0.1}
    image_size: 64
    resize: letterbox
    batch_size: 16
    natural_ratio: 0.25
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.1}}
    on_bad_sample: skip
