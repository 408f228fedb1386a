# Screening, levers 1 and 7: the entropy coefficient decays linearly to 0 over the run (sharpening).
root: runs/screen
scenarios: [cacc_catchup, cacc_slowdown]
seeds: [0, 1]
steps: 200000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
algos: [neurcomm, imagcomm]
grid: {a2c.entropy_decay: [linear]}
