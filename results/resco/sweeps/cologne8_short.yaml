# A short training on RESCO Cologne 8: NeurComm and ImagComm with the paper presets, 30k control
# steps per run (about 40 episodes of 720 decisions, 3 % of the paper's 1M budget), one seed,
# evaluated on the same 10 held-out seeds as the controllers (2000..2090). It shows where a
# briefly trained policy stands against fixed_time, greedy and max_pressure, not what a trained
# one reaches.
root: runs/resco
scenarios: [atsc_cologne8]
algos: [neurcomm, imagcomm]
seeds: [0]
steps: 30000
eval_episodes: 10
workers: 1
