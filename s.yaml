defaults:
  agents: 1
  env:
    steps: 20
  sleep: 0.05
groups:
  Line-v0:
    vary:
      seed:
      - 0
      - 1
      - 2
      - 3
      - 4
      - 5
kind: toy
profiles:
  paper: {}
