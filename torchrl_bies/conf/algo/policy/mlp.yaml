# The BiES policy: an MLP with tanh units (the paper's ES policy), state-normalised with the dataset's statistics
hidden: [64, 64]
activation: tanh
