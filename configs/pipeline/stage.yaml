# Shared by every stage's app: outputs go to out= (multirun: out/<job number>), no chdir, quiet logs.
out: ???
hydra:
  run:
    dir: ${out}
  sweep:
    dir: ${out}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  output_subdir: .hydra
