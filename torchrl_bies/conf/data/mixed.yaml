# Offline dataset: level 'mixed' (D4RL protocol). source: generated | minari | d4rl
level: mixed
source: generated
dataset_id: null   # minari/d4rl id overriding the default built from env and level
path: null         # a local D4RL HDF5 file (source=d4rl)
num_steps: 1000000 # transitions per base level (generated)
seed: 0            # generation seed (generated)
nonfinite: raise   # raise | drop rows with NaN/inf
actions_out_of_bounds: warn  # warn | clip | raise: dataset actions outside the env's bounds
