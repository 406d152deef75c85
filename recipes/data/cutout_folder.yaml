blindkit_recipe: 1
# Your own RGBA cut-outs (alpha = mask), pasted onto a folder of plain images that do not show
# the class. Layout: data/cutouts/<class>/*.png and data/backgrounds/**/*.jpg.
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: cutout-folder
        init_args: {root: data/cutouts}
      - class_path: image-folder
        init_args: {root: data/backgrounds}
    class_set: {class_path: classes, init_args: {names: [car]}}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 3, scale: [0.15, 0.45], brightness: 0.1, contrast: 0.1, feather: 0.5}
    image_size: 128
    batch_size: 16
