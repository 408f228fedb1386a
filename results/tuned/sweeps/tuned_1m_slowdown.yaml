# A check of the table's budget on Slow-down: ImagComm under the tuned preset for the paper's
# full 1M control steps (seeds 0 and 1), beside the table's 500k-step runs of the same seeds.
# Its own sweep file over the same root as tuned_1m_check.yaml.
root: runs/tuned_1m_check
scenarios: [cacc_slowdown]
algos: [imagcomm]
seeds: [0, 1]
steps: 1000000
preset: tuned
eval_episodes: 50
workers: 2
