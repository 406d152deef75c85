blindkit_recipe: 1
# Face-attribute blindness to hats: face_glasses_blind with another class of the same masks
# (CelebAMask-HQ's `hat`). A recipe composes another and overrides one key.
#   blindkit fit --config face_hats_blind
compose: [face_glasses_blind]
data:
  init_args:
    class_set: {class_path: classes, init_args: {names: [hat]}}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 1, scale: [0.4, 0.7], rotation: 5, translate: 0.2, feather: 1.0}
