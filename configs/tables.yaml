# sapling-jax tables runs=[DIR,…] out=DIR — collect runs (e.g. a multirun sweep folder) into one table,
# grouped by each job's overrides (seeds pooled), every metric as mean ± std -> tables.{csv,md,tex}, tables.json
defaults:
  - pipeline/stage@_here_
  - _self_
runs: ???
by: [config]          # also e.g. [config, sapling]
