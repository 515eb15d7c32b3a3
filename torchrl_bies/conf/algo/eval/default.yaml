# Real-environment evaluation of θ: deterministic policy, episodes reset with seeds 10000 + seed + i
every: 10               # period (iterations)
episodes: 10
