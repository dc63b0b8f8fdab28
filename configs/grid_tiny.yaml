# A tiny grid that exercises every part of the experiment pipeline in a few minutes.
name: tiny
methods: [graff, none, expert]
seeds: [0, 1]
conditions: [clean, noisy]
objects: [mug]
eval_objects: {seen: [mug], novel: [saucepan]}
train: {preset: smoke, steps: 256, obs: [proprio, distances], n_envs: 1}
eval: {episodes: 2}
robustness: {mass_ratios: [0.5, 1.0], scale_ratios: [0.9, 1.1], episodes: 1, methods: [expert]}
