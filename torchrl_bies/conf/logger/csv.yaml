# torchrl.record.loggers.CSVLogger under the run directory
backend: csv
project: torchrl_bies
