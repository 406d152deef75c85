# The sizes of `blindkit experiment carpark` (blindkit.experiments.carpark_presets.Preset):
# one preset per top-level key, one setting a line; every key is checked against Preset's
# fields and types when blindkit loads this file.

# A 2-core CPU, one seed: 64 px, a frame every metre, short trainings. From nothing with the
# residual heads: 39.8 minutes on an AVX512-BF16 EPYC in bf16 (2026-12-20) and 109 minutes on
# an AVX2-only EPYC in fp32 (2026-12-23), both at load 2; the target is 30 (docs/localisation.md).
# The reference row (issue 26, `reference` on by default) adds a residual head per camera and
# one on Table I: about +35 min on the AVX2 box, +14 min on the BF16 one (not yet measured).
small:
  size: 64
  floor_spacing: 0.5
  run_spacing: 1.0
  pretrain_pairs: 2400
  pretrain_days: 4
  vq_channels: 64
  vq_res_channels: 32
  vq_embed_dim: 32
  vq_codes: 256
  vq_steps: 900
  vq_batch: 16
  head_channels: 64
  head_hidden: 256
  head_epochs_floor: 100
  head_epochs_run: 100
  posenet_widths: [16, 32, 64, 128]
  posenet_hidden: 256
  posenet_epochs_floor: 100
  posenet_epochs_run: 100
  pose_batch: 32
  pose_lr: 3.0e-4
  precision: auto
  accelerator: cpu
  threads: 1
  pose_augment: true   # pose-preserving warps for every pose model (docs/localisation.md)
  storey_weight: 10.0  # the storey term of the Tables II/III models (0: the paper's heads)
  head: residual       # residual stages + global pooling on the frozen latents (docs/localisation.md)

# One camera for a distraction sweep (issue 26): `small` on the wide centre camera only, its
# Tables II / II-b / III and the car sensitivity (the changed-car runs D1T3 and D2T1 the sweep
# is about; Table I, cross-floor, is dropped: its own data and three more models), with the
# reference row: small's protocol, so with the same code its centre-camera cells are small's
# (PoseNet, which reads no encoder, gives D1T1 / D1T3 / D2T1 2.19 / 2.52 / 4.99 m at seed 0 in
# both; the 2026-12-20 small run predates session 11's quantiser change, so its heads differ).
# Measured 2026-12-24 on the AVX512-BF16 box in bf16 (load 2), one seed from nothing ~675 s
# (data 31 s, encoders 133 s in the sweep, four pose models 510 s in its rerun at 100 epochs);
# on the AVX2 box in fp32, estimated by
# small's 109 / 39.8 ratio: ~31 min. Halving the pose epochs (50) halves the pose stage and
# cost PoseNet 1.8 m on D1T1 (docs/localisation.md).
fast:
  size: 64
  floor_spacing: 0.5
  run_spacing: 1.0
  pretrain_pairs: 2400
  pretrain_days: 4
  vq_channels: 64
  vq_res_channels: 32
  vq_embed_dim: 32
  vq_codes: 256
  vq_steps: 900
  vq_batch: 16
  head_channels: 64
  head_hidden: 256
  head_epochs_floor: 100
  head_epochs_run: 100
  posenet_widths: [16, 32, 64, 128]
  posenet_hidden: 256
  posenet_epochs_floor: 100
  posenet_epochs_run: 100
  pose_batch: 32
  pose_lr: 3.0e-4
  precision: auto
  accelerator: cpu
  threads: 1
  pose_augment: true
  storey_weight: 10.0
  head: residual
  cameras: centre      # the wide camera (100 degrees): one camera, a third of the pose stage
  crossfloor: false    # Table I off: the sweep's figures are the cross-run changed-car runs
  reference: true

# The full protocol for a GPU: 128 px, 2500-4000 frames per camera and run, the paper's
# 100 (Table I) and 500 (Tables II/III) epochs at lr 1e-4.
paper:
  size: 128
  floor_spacing: 0.1
  run_spacing: 0.25
  pretrain_pairs: 40000
  pretrain_days: 12
  vq_channels: 128
  vq_res_channels: 32
  vq_embed_dim: 64
  vq_codes: 512
  vq_steps: 30000
  vq_batch: 64
  head_channels: 128
  head_hidden: 1024
  head_epochs_floor: 100
  head_epochs_run: 500
  posenet_widths: [64, 128, 256, 512]
  posenet_hidden: 2048
  posenet_epochs_floor: 100
  posenet_epochs_run: 500
  pose_batch: 64
  pose_lr: 1.0e-4
  precision: auto
  accelerator: auto
  threads: null  # torch's default

# A seconds-long run of every stage, for the tests.
smoke:
  size: 32
  floor_spacing: 4.0
  run_spacing: 6.0
  pretrain_pairs: 48
  pretrain_days: 2
  vq_channels: 16
  vq_res_channels: 8
  vq_embed_dim: 8
  vq_codes: 32
  vq_steps: 4
  vq_batch: 8
  head_channels: 16
  head_hidden: 32
  head_epochs_floor: 2
  head_epochs_run: 2
  posenet_widths: [8, 8, 16, 16]
  posenet_hidden: 32
  posenet_epochs_floor: 1
  posenet_epochs_run: 1
  pose_batch: 16
  pose_lr: 1.0e-3
  precision: 32-true
  accelerator: cpu
  threads: 1
  floors: 3
  pose_augment: true
  storey_weight: 10.0

# `fast`'s protocol (one camera, no Table I, the reference row) at `smoke`'s sizes: the
# sweep's end-to-end test (seconds per level).
smoke_fast:
  size: 32
  floor_spacing: 4.0
  run_spacing: 6.0
  pretrain_pairs: 32
  pretrain_days: 2
  vq_channels: 16
  vq_res_channels: 8
  vq_embed_dim: 8
  vq_codes: 32
  vq_steps: 4
  vq_batch: 8
  head_channels: 16
  head_hidden: 32
  head_epochs_floor: 1
  head_epochs_run: 1
  posenet_widths: [8, 8, 16, 16]
  posenet_hidden: 32
  posenet_epochs_floor: 1
  posenet_epochs_run: 1
  pose_batch: 16
  pose_lr: 1.0e-3
  precision: 32-true
  accelerator: cpu
  threads: 1
  floors: 3
  pose_augment: true
  storey_weight: 10.0
  head: residual
  cameras: centre
  crossfloor: false
  reference: true
