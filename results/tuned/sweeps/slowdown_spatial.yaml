# Slow-down stability study: each agent's reward spatially discounted (coop_gamma 0.8, the
# neighbour at distance d weighted 0.8^d, reward_norm 800: IA2C's reference settings) instead of
# the global reward, so the follower of the braking leader feels its own headway first.
# ImagComm, 500k control steps, 3 seeds.
root: runs/tuned_slowdown
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1, 2]
steps: 500000
preset: tuned
eval_seeds: "5000:5500:10"    # validation episodes, disjoint from the evaluation and training seeds
workers: 1
grid: {a2c.coop_gamma: [0.8], a2c.reward_norm: [800]}
