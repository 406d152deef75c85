blindkit_recipe: 1
# Blindness from unannotated images: a segmentation callable makes the class masks. Here the
# example segmenter finds fluorescent-yellow pixels (high-visibility vests); for real
# photographs name your own function or model wrapper instead:
#   segmenter: my_package.segment_vests          # any callable (3, H, W) -> (H, W) mask
#
#   pip install plugins/segmasks
#   blindkit recipe show plugins/segmasks/recipes/hivis_blind.yaml > mine.yaml
#   # point image_dir at your photos and the image-folder root at photos without the class
#   blindkit fit --config mine.yaml
compose: [model/blind_cpu, trainer/cpu]
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: segmenter-masks
        init_args:
          image_dir: data/photos
          segmenter:
            class_path: blindkit_segmasks.ColourRange
            init_args: {lower: [0.75, 0.75, 0.0], upper: [1.0, 1.0, 0.35]}
          class_name: hi-vis
          min_area: 64
          cache_dir: runs/segmasks_cache
      - class_path: image-folder
        init_args: {root: data/backgrounds}
    class_set: {class_path: classes, init_args: {names: [hi-vis]}}
    image_size: 64
    batch_size: 16
    natural_ratio: 0.25
