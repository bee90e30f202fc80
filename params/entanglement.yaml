# Fig. 7: UQC with one qubit, and with 2 and 4 qubits in full and partial encoding,
# each with and without the CZ ring (docs/study.md#s7, paper Table 4). L = 5 everywhere.
kind: dqn
description: "Entanglement: UQC 1, 2, 4 qubits, full and partial encoding, CZ ring on/off (Fig. 7)"
defaults:
  agents: 10
  seed: 0
  model: {n_layers: 5}
groups:
  CartPole-v0:
    set: &cartpole
      env: CartPole-v0
      dqn: {episodes: 1000, batch_size: 16, update_every: 1, target_every: 1, buffer_size: 10000}
      model: {rescaling: skolik}
    vary:
      model.family: [uqc_full, uqc_partial]
      model.entanglement: [true, false]
      qubits:
        - {label: "2", set: {model: {n_qubits: 2, observables: [Z0, Z1]}}}
        - {label: "4", set: {model: {n_qubits: 4, observables: [Z0Z1, Z2Z3]}}}
  CartPole-v0 single qubit:
    set:
      <<: *cartpole
      model: {family: uqc_single, n_qubits: 1, observables: [Z0, X0], rescaling: skolik}
  Acrobot-v1:
    set: &acrobot
      env: Acrobot-v1
      dqn: {episodes: 500, batch_size: 32, update_every: 5, target_every: 250, buffer_size: 50000}
      model: {rescaling: expectation}
    vary:
      model.family: [uqc_full, uqc_partial]
      model.entanglement: [true, false]
      qubits:
        - {label: "2", set: {model: {n_qubits: 2, observables: [Z0, Z0Z1, Z1]}}}
        - {label: "4", set: {model: {n_qubits: 4, observables: [Z0, Z1Z2, Z3]}}}
  Acrobot-v1 single qubit:
    set:
      <<: *acrobot
      model: {family: uqc_single, n_qubits: 1, observables: [Z0, Y0, X0], rescaling: expectation}
profiles:
  paper: {}
  quick:
    defaults: {agents: 3}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 150}}}
      CartPole-v0 single qubit: {set: {dqn: {episodes: 150}}}
      Acrobot-v1: {set: {dqn: {episodes: 40}}}
      Acrobot-v1 single qubit: {set: {dqn: {episodes: 40}}}
  smoke:
    defaults: {agents: 2}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 3}}}
      CartPole-v0 single qubit: {set: {dqn: {episodes: 3}}}
      Acrobot-v1: {set: {dqn: {episodes: 1}}}
      Acrobot-v1 single qubit: {set: {dqn: {episodes: 1}}}
