# torchrl.record.loggers.WandbLogger; offline unless WANDB_MODE says otherwise
backend: wandb
project: torchrl_bies
mode: offline
