blindkit_recipe: 1
# Car-blind pairs from the two fully annotated local COCO sets: COCO128 (47 cars, 640 px) and
# coco_mini (48 cars, 320 px). coco_person1k annotates only persons, so it can give neither
# cars nor car-free backgrounds. min_area is in each source's pixels (100 at 640 px is 25 at
# 320 px). COCO's cars are small: min_visibility 0.3 and an overlay scale of 0.25-0.5.
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          name: coco128
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
          min_area: 100
          min_visibility: 0.3
      - class_path: coco
        init_args:
          name: coco_mini
          annotation_file: ../shared/data/coco_mini/annotations/instances.json
          image_dir: ../shared/data/coco_mini/images
          min_area: 25
          min_visibility: 0.3
    class_set: {class_path: car}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.25, 0.5], rotation: 5, brightness: 0.1}
    image_size: 64
    resize: resize
    batch_size: 16
    natural_ratio: 0.25
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.25, seed: 1}}
    on_bad_sample: skip
