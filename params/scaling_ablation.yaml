# Fig. 3 (returns) and Fig. 4 (gradients): Skolik baseline vs data re-uploading,
# trainable input scaling on/off, trainable output scaling on/off (docs/study.md#s7, paper Table 2).
kind: dqn
description: "Scaling ablation: Skolik baseline and re-uploading, input and output scaling on/off (Fig. 3, 4)"
defaults:
  agents: 10
  seed: 0
  model: {n_qubits: 4, n_layers: 5}
groups:
  CartPole-v0:
    set:
      env: CartPole-v0
      dqn: {episodes: 1000, batch_size: 16, update_every: 1, target_every: 1, buffer_size: 10000}
      # the encoding angle lambda * arctan(obs) of the code that made the CartPole figures (docs/study.md#s10-provenance)
      model: {observables: [Z0Z1, Z2Z3], rescaling: skolik, encoding: linear}
    vary: &ablation
      model.family: [skolik_baseline, skolik_reuploading]
      model.input_scaling: [true, false]
      model.output_scaling: [true, false]
  Acrobot-v1:
    set:
      env: Acrobot-v1
      dqn: {episodes: 500, batch_size: 32, update_every: 5, target_every: 250, buffer_size: 50000}
      model: {observables: [Z0, Z1Z2, Z3], rescaling: expectation}
    vary: *ablation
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
