# Fig. 9: full-encoding UQC with n = 2, 4, ..., 12 qubits (docs/study.md#s7, paper Table 5).
# CartPole: two half products; Acrobot: three groups as in the authors' code (n = 2, 4 as in Fig. 7).
kind: dqn
description: "Qubit scaling: full-encoding UQC, n = 2..12 (Fig. 9)"
defaults:
  agents: 10
  seed: 0
  model: {family: uqc_full, n_layers: 5, entanglement: true}
groups:
  CartPole-v0:
    set:
      env: CartPole-v0
      dqn: {episodes: 500, batch_size: 16, update_every: 1, target_every: 1, buffer_size: 10000}
      model: {rescaling: skolik}
    vary:
      qubits:
        - {label: "2", set: {model: {n_qubits: 2, observables: [Z0, Z1]}}}
        - {label: "4", set: {model: {n_qubits: 4, observables: [Z0Z1, Z2Z3]}}}
        - {label: "6", set: {model: {n_qubits: 6, observables: [Z0Z1Z2, Z3Z4Z5]}}}
        - {label: "8", set: {model: {n_qubits: 8, observables: [Z0Z1Z2Z3, Z4Z5Z6Z7]}}}
        - {label: "10", set: {model: {n_qubits: 10, observables: [Z0Z1Z2Z3Z4, Z5Z6Z7Z8Z9]}}}
        - {label: "12", set: {model: {n_qubits: 12, observables: [Z0Z1Z2Z3Z4Z5, Z6Z7Z8Z9Z10Z11]}}}
  Acrobot-v1:
    set:
      env: Acrobot-v1
      dqn: {episodes: 500, batch_size: 32, update_every: 5, target_every: 250, buffer_size: 50000}
      model: {rescaling: expectation}
    vary:
      qubits:
        - {label: "2", set: {model: {n_qubits: 2, observables: [Z0, Z0Z1, Z1]}}}
        - {label: "4", set: {model: {n_qubits: 4, observables: [Z0, Z1Z2, Z3]}}}
        - {label: "6", set: {model: {n_qubits: 6, observables: [Z0Z1, Z2Z3, Z4Z5]}}}
        - {label: "8", set: {model: {n_qubits: 8, observables: [Z0Z1, Z2Z3Z4Z5, Z6Z7]}}}
        - {label: "10", set: {model: {n_qubits: 10, observables: [Z0Z1Z2, Z3Z4Z5Z6, Z7Z8Z9]}}}
        - {label: "12", set: {model: {n_qubits: 12, observables: [Z0Z1Z2Z3, Z4Z5Z6Z7, Z8Z9Z10Z11]}}}
profiles:
  paper: {}
  quick:
    defaults: {agents: 3}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 100}}}
      Acrobot-v1: {set: {dqn: {episodes: 25}}}
  smoke:
    defaults: {agents: 2}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 2}}}
      Acrobot-v1: {set: {dqn: {episodes: 1}}}
