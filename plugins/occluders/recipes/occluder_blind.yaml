blindkit_recipe: 1
# An encoder blind to occluders: random textured polygons pasted onto your own images, so the
# latent is the same with and without things in front of the scene.
#
#   pip install plugins/occluders
#   blindkit recipe show plugins/occluders/recipes/occluder_blind.yaml > mine.yaml
#   # point the image-folder root at your images (pictures of scenes, no occluders needed)
#   blindkit fit --config mine.yaml
#
# The model and trainer come from the shipped fragments (compose); the data is this plugin's.
compose: [model/blind_cpu, trainer/cpu]
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: procedural-occluders
        init_args: {count: 512, size: 64, vertices: [3, 9], brightness: 0.2, seed: 0}
      - class_path: image-folder
        init_args: {root: data/backgrounds}
    class_set: {class_path: occluders}
    overlay:
      class_path: blindkit.data.overlay.Overlay
      init_args: {k_min: 1, k_max: 3, scale: [0.15, 0.5], rotation: 180, translate: 0.9}
    image_size: 64
    batch_size: 16
