blindkit_recipe: 1
# Visual place recognition across car-park runs on a frozen encoder (recall@1, recall@5).
# Does a car-blind latent recognise the same place when the cars have changed? Run it once
# with the car-blind and once with the non-blind encoder of `blindkit experiment carpark`:
#
#   pip install plugins/placerec
#   blindkit experiment carpark --out runs/carpark        # data and both encoders
#   blindkit fit --config plugins/placerec/recipes/place_recognition.yaml
#   blindkit fit --config plugins/placerec/recipes/place_recognition.yaml \
#       --model.init_args.encoder runs/carpark/encoders/nonblind.ckpt
#
# Training pairs a frame of D1T1 with the nearest frame of D1T2 (same day, cars churned);
# evaluation looks up every D2T1 frame (another day: other cars, other light) among D1T1's.
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 20
  logger: false
  enable_model_summary: false
  num_sanity_val_steps: 0
model:
  class_path: place-recognition
  init_args:
    encoder: runs/carpark/encoders/blind.ckpt
    descriptor_dim: 128
    temperature: 0.07
    positive_radius: 2.0
    recall_at: [1, 5]
    lr: 0.001
    cache_latents: true
data:
  class_path: carpark-places
  init_args:
    root: runs/carpark/data/crossrun
    train: [D1T1/centre, D1T2/centre]
    database: D1T1/centre
    queries: [D2T1/centre]
    pair_radius: 2.0
    batch_size: 32
