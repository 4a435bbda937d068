controller:
  batch_size: 64
  time_steps: 20
