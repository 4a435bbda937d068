controller:
  batch_size: 64
  batch_size: 32
