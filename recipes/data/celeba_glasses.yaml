blindkit_recipe: 1
# Face-attribute blindness from per-class mask PNGs (CelebAMask-HQ layout <id>_<class>.png):
# blind to eyeglasses (`eye_g`). CelebAMask-HQ's masks are 512 px for 1024 px images, hence
# resize_masks. Faces without glasses are the backgrounds.
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: mask-folder
        init_args:
          image_dir: data/CelebAMask-HQ/CelebA-HQ-img
          mask_dir: data/CelebAMask-HQ/CelebAMask-HQ-mask-anno
          resize_masks: true
    class_set: {class_path: classes, init_args: {names: [eye_g]}}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 1, scale: [0.35, 0.55], rotation: 5, translate: 0.3, feather: 1.0}
    image_size: 128
    resize: resize
    batch_size: 16
    natural_ratio: 0.25
