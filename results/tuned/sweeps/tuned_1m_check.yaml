# A check of the table's budget: IA2C on CACC Catch-up under the tuned preset for the paper's
# full 1M control steps (seeds 0 and 1), beside the table's 500k-step runs of the same seeds.
root: runs/tuned_1m_check
scenarios: [cacc_catchup]
algos: [ia2c]
seeds: [0, 1]
steps: 1000000
preset: tuned
eval_episodes: 50
workers: 2
