# Gymnasium MuJoCo v5 task (short name; see torchrl_bies.data.registry.ENVS)
name: walker2d
