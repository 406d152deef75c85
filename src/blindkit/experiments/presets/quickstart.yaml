# The sizes of `blindkit experiment quickstart` (blindkit.experiments.quickstart.Preset):
# one preset per top-level key, one setting a line; every key is checked against Preset's
# fields and types when blindkit loads this file.

# About ten minutes on a 2-core CPU: 64 px, the recipe as shipped.
default:
  size: 64
  floors: 3
  pretrain_pairs: 800
  pretrain_days: 4
  eval_pairs: 160
  overlay_set_n: 200

# Seconds: every stage with tiny sizes, for the tests (recipes/experiments/quickstart_tiny.yaml).
tiny:
  size: 32
  floors: 2
  pretrain_pairs: 24
  pretrain_days: 2
  eval_pairs: 16
  overlay_set_n: 8
  eval_batch: 8
  recipe: experiments/quickstart_tiny
