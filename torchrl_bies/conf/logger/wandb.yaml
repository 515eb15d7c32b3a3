# torchrl.record.loggers.WandbLogger; mode null: $WANDB_MODE if set, else offline (an explicit mode wins)
backend: wandb
project: torchrl_bies
mode: null
