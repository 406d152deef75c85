blindkit_recipe: 1
# Car-blind pairs from COCO instances (the paper's car-park distractor class).
#   blindkit fit --config experiments/tiny_blind --config data/coco_car
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
          min_area: 256
          min_visibility: 0.5
    class_set: {class_path: car}
    image_size: 64
    batch_size: 16
    natural_ratio: 0.25
    on_bad_sample: skip
