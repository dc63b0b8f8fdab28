# Issue 5's comparison on a CPU budget: the graff prior against no prior on one object,
# state-only observations, three seeds each (about 4 minutes per run on 2 cores).
#   graff experiment configs/grid_priors_cpu.yaml --out runs/priors_cpu
name: priors_cpu
methods: [graff, none]
seeds: [0, 1, 2]
conditions: [clean]
objects: [mug]
train: {preset: cpu, steps: 102400, obs: [proprio, distances]}
eval: {episodes: 10}
