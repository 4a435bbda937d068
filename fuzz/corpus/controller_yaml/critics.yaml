rollout:
  precision: bf16
critics:
  - name: goal
    weight: 2.0
