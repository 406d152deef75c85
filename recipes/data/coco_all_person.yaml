blindkit_recipe: 1
# Person-blind pairs from the three local COCO sets (../shared/data): COCO128 (640 px, all
# classes annotated), coco_mini (320 px, all classes) and coco_person1k (320 px, one person
# per photo and nothing else annotated, so `complete: false`: it gives natural images and
# cut-outs, never backgrounds). Backgrounds are the person-free photos of COCO128 and
# coco_mini. Each source has its own name (two files are called instances.json) and its own
# min_area, which is in the source's pixels: 400 at 640 px is 100 at 320 px, the same objects.
#   blindkit data preview --config experiments/coco_all_person_blind --out preview.png
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: coco
        init_args:
          name: coco128
          annotation_file: ../shared/data/coco128/annotations/instances_train2017.json
          image_dir: ../shared/data/coco128/train2017
          min_area: 400
          min_visibility: 0.6
      - class_path: coco
        init_args:
          name: coco_mini
          annotation_file: ../shared/data/coco_mini/annotations/instances.json
          image_dir: ../shared/data/coco_mini/images
          min_area: 100
          min_visibility: 0.6
      - class_path: coco
        init_args:
          name: coco_person1k
          annotation_file: ../shared/data/coco_person1k/annotations/instances.json
          image_dir: ../shared/data/coco_person1k/images
          min_area: 100
          min_visibility: 0.6
          complete: false
    class_set: {class_path: person}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 2, scale: [0.3, 0.7], rotation: 10, brightness: 0.1}
    image_size: 64
    resize: resize
    batch_size: 16
    natural_ratio: 0.25
    # One split by image across the sets: the key is the COCO file name, so a val2017 photo
    # in both coco_mini and coco_person1k is held out in both or in neither. 25 % with seed 1
    # holds out the same COCO128 images as the COCO128-only recipes.
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.25, seed: 1}}
    on_bad_sample: skip
