# Fig. 8 / Table 6: variance over 1000 uniformly initialised full-encoding UQC agents of the
# gradient norm at the first CartPole-v0 training step, n = 2..16, local vs global cost (docs/study.md#s6).
kind: barren_plateau
description: "Barren plateau: first-step gradient variance vs n, local and global cost (Fig. 8)"
defaults:
  agents: 1000
  seed: 0
  n_layers: 5
  batch_size: 16
  qubits: [2, 4, 6, 8, 10, 12, 14, 16]
groups:
  local:
    set: {cost: local}
  global:
    set: {cost: global}
profiles:
  paper: {}
  quick:
    defaults: {agents: 500, qubits: [2, 4, 6, 8, 10, 12, 14]}
  smoke:
    defaults: {agents: 16, qubits: [2, 4, 6]}
