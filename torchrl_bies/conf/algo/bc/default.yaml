# Behaviour cloning gives θ₀ (the paper's initialisation)
enabled: true
steps: 20000
batch_size: 256
lr: 1.0e-3
holdout: 5000
