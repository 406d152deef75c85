blindkit_recipe: 1
# Every GPU of the machine with DistributedDataParallel (see docs/scaling.md). The EMA
# codebooks all-reduce their statistics, so every rank keeps the same codes. The batch size
# in data is per GPU; several machines: add --trainer.num_nodes N and launch with torchrun/SLURM.
seed_everything: 0
trainer:
  accelerator: gpu
  devices: -1
  strategy: ddp
  precision: auto
  max_steps: 30000
  log_every_n_steps: 50
  limit_val_batches: 8
