# An example sweep (tests/test_sweep.py runs it): `vsa sweep examples/sweep.yaml --out sweep.csv`.
# base: one configuration (the keys of vsa.sweep.DEFAULTS); grid: key -> [values], every combination;
# monte_carlo: {n, seed}, n perturbed plants per grid point; the run options out (the CSV), cache
# (rows kept in ~/.cache/vsa/sweep, or $VSA_CACHE_DIR/sweep), n_jobs, scheduler (a Dask address), max_runs.
base:
  duration: 0.5                  # s of the paper's reference (16 for the whole experiment)
  backend: core                  # the taught classes; auto: compiled C when a compiler works
  emulation: {counts_per_rev: rig, delay: 1.25e-3}     # the rig's encoders, the paper's SLMPC time
grid:
  controller: [slmpc, rti]
monte_carlo: {n: 2, seed: 0}     # two plants, each physical parameter within +-20 %
n_jobs: -1                       # one worker per core (at most one per run)
