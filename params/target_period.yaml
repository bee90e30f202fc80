# Fig. 5 (returns, loss) and Fig. 6 (gradients): the target-network period C
# for the Skolik re-uploading model with both scalings (docs/study.md#s7, paper Table 3).
kind: dqn
description: "Target period C: Skolik re-uploading, both scalings trainable (Fig. 5, 6)"
defaults:
  agents: 10
  seed: 0
  model: {family: skolik_reuploading, n_qubits: 4, n_layers: 5, input_scaling: true, output_scaling: true}
groups:
  CartPole-v0:
    set:
      env: CartPole-v0
      dqn: {episodes: 300, batch_size: 16, update_every: 1, buffer_size: 10000}
      # lambda * arctan(obs), as the C = 1 line's code; for C > 1 the authors' history cannot settle the encoding,
      # and the figure varies C alone (docs/study.md#s10-provenance)
      model: {observables: [Z0Z1, Z2Z3], rescaling: skolik, encoding: linear}
    vary:
      dqn.target_every: [1, 500, 1000, 2500]
  Acrobot-v1:
    set:
      env: Acrobot-v1
      dqn: {episodes: 300, batch_size: 32, update_every: 5, buffer_size: 50000}
      model: {observables: [Z0, Z1Z2, Z3], rescaling: skolik}
    vary:
      dqn.target_every: [100, 1000, 2500, 5000]
profiles:
  paper: {}
  quick:
    defaults: {agents: 3}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 150}}}
      Acrobot-v1: {set: {dqn: {episodes: 40}}}
  smoke:
    defaults: {agents: 2}
    groups:
      CartPole-v0: {set: {dqn: {episodes: 3}}}
      Acrobot-v1: {set: {dqn: {episodes: 1}}}
