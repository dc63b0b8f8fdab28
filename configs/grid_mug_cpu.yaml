# Issue 15's comparison on the mug at the CPU budget: GRAFF against the CoM and No-Prior
# baselines, state observations, the cpu preset's 2.5M steps per run, two seeds each,
# 100 deterministic evaluation episodes over the mug's yaw range.
#   graff experiment configs/grid_mug_cpu.yaml --out runs/mug_cpu
name: mug_cpu
methods: [graff, com, none]
seeds: [0, 1]
conditions: [clean]
objects: [mug]
train: {preset: cpu, obs: [proprio, distances]}
eval: {episodes: 100}
