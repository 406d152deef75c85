blindkit_recipe: 1
# Blind to a class group: car, truck, bus and motorcycle (the `vehicles` class set).
# Any other combination: class_set: {class_path: classes, init_args: {names: [car, bus], groups: [animals]}}
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
    class_set: {class_path: vehicles}
    image_size: 64
    batch_size: 16
    on_bad_sample: skip
