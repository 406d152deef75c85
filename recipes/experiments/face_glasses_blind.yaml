blindkit_recipe: 1
# Face-attribute blindness: an encoder that cannot represent eyeglasses (CelebAMask-HQ masks
# <id>_eye_g.png read by the mask-folder provider), 128 px faces.
#   blindkit fit --config face_glasses_blind
compose: [model/blind_cpu, data/celeba_glasses, trainer/cpu]
