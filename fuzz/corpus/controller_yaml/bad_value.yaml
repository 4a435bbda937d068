controller:
  temperature: -1
