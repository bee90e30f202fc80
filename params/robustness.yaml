# Robustness (docs/study.md#s11): each variant reruns one paper study under the same profile with one change,
# beside that study's own runs, and the robustness notebook sets their verdicts side by side.
#   set: dotted keys changed in every rerun; where: "AXIS=V" -> keys changed only in the runs it names;
#   only: which of the study's runs; pool: also judge the reference's and the rerun's agents together
#   (a second seed, more agents); claims: only these claims' rows (default: all the study gives).
description: "Robustness: the paper's verdicts under a second seed and under the choices the paper leaves open"
variants:
  seed_1:
    study: target_period
    about: "a second master seed (seed 1), everything else equal"
    set: {seed: 1}
    pool: true
  seed_1_ablation:
    study: scaling_ablation
    about: "a second master seed (seed 1), everything else equal"
    set: {seed: 1}
    pool: true
  encoding_atan_ablation:
    study: scaling_ablation
    about: "the authors' later encoding atan(lambda s) on CartPole-v0 instead of lambda s (docs/study.md#s1-2)"
    set: {model.encoding: atan}
    only: [group=CartPole-v0]
  encoding_atan:
    study: target_period
    about: "the authors' later encoding atan(lambda s) on CartPole-v0 instead of lambda s (docs/study.md#s1-2)"
    set: {model.encoding: atan}
    only: [group=CartPole-v0]
  seed_1_plateau:
    study: barren_plateau
    about: "a second master seed (seed 1): another 1000 parameter sets per n"
    set: {seed: 1}
  truncation:
    study: scaling_ablation
    about: "time-limit truncation bootstrapped (the modern DQN reading; the authors' gym made it terminal)"
    set: {dqn.bootstrap_truncation: true}
    only: [group=CartPole-v0, output_scaling=True]  # the four CartPole models that learn: only they reach the limit
  agents_23:
    study: scaling_ablation
    about: "13 more agents (seed 0, agents 10 to 22) for claim 3's Acrobot pair with input scaling, 23 per arm"
    set: {first_agent: 10, agents: 13}  # agent k draws from (seed, k): agents 0-9 are the reference's own
    only: [group=Acrobot-v1, input_scaling=True, output_scaling=True]
    pool: true
    claims: ["3"]
  agents_39:
    study: entanglement
    about: "29 more agents (seed 0, agents 10 to 38) for claim 7's Acrobot partial-encoding runs, 39 per arm"
    set: {first_agent: 10, agents: 29}  # the power column's 39 per arm (docs/study.md#s11)
    only: [group=Acrobot-v1, family=uqc_partial]
    pool: true
    claims: ["7"]
  agents_46:
    study: scaling_ablation
    about: "36 more agents (seed 0, agents 10 to 45) for claim 2's CartPole re-uploading pair, 46 per arm"
    set: {first_agent: 10, agents: 36}  # the power column's 46 per arm (docs/study.md#s11)
    only: [group=CartPole-v0, family=skolik_reuploading, output_scaling=True]
    pool: true
    claims: ["2"]
  agents_74:
    study: scaling_ablation
    about: "64 more agents (seed 0, agents 10 to 73) for claim 3's Acrobot pair with input scaling, 74 per arm"
    set: {first_agent: 10, agents: 64}  # after agents_23 left it open, the power column asked for 74 (agents 10-22 are agents_23's)
    only: [group=Acrobot-v1, input_scaling=True, output_scaling=True]
    pool: true
    claims: ["3"]
  observables:
    study: qubit_scaling
    about: "Table 5's Acrobot observables (Z_0, Z_1...Z_{n-2}, Z_{n-1}) instead of the authors' code's groups, both judged on n = 2 to 8"
    where:  # n = 2 and 4: Table 5 and the authors' code agree (three actions need Z0Z1 at n = 2)
      qubits=6: {model.observables: [Z0, Z1Z2Z3Z4, Z5]}
      qubits=8: {model.observables: [Z0, Z1Z2Z3Z4Z5Z6, Z7]}
    only: [group=Acrobot-v1, "qubits=2,4,6,8"]
  data_seed_1:
    study: supervised
    about: "another make_classification dataset per n (data seed 1), the same models"
    set: {data_seed: 1}
  data_seed_2:
    study: supervised
    about: "another make_classification dataset per n (data seed 2), the same models"
    set: {data_seed: 2}
  data_seed_3:
    study: supervised
    about: "another make_classification dataset per n (data seed 3), the same models"
    set: {data_seed: 3}
  data_seed_4:
    study: supervised
    about: "another make_classification dataset per n (data seed 4), the same models"
    set: {data_seed: 4}
  shared_batches:
    study: supervised
    about: "the models of one n see the same mini-batches (batches: shared) instead of each its own order"
    set: {batches: shared}
    only: ["data_seed=0"]  # the reference's first dataset, the one it was run on
  epochs_10:
    study: supervised
    about: "10 epochs instead of 50 (the paper gives no epoch count)"
    set: {epochs: 10}
    only: ["data_seed=0"]
    reread: "the first 10 epochs of the 50-epoch training"
  epochs_25:
    study: supervised
    about: "25 epochs instead of 50 (the paper gives no epoch count)"
    set: {epochs: 25}
    only: ["data_seed=0"]
    reread: "the first 25 epochs of the 50-epoch training"
  epochs_100:
    study: supervised
    about: "100 epochs instead of 50 (the paper gives no epoch count)"
    set: {epochs: 100}
    only: ["data_seed=0"]
    reread: "the 50-epoch training, continued to 100"
  # Tables 4 and 5 give the UQC studies Table 3's target periods; the reference runs C = 1 (CartPole-v0) and
  # 250 (Acrobot-v1, as scaling_ablation). One variant per other C, n = 2 to 8 (qubit_scaling) and 2, 4
  # (entanglement): docs/study.md#s11 has their compute.
  uqc_C500_100:
    study: qubit_scaling
    about: "Table 5's target period C = 500 (CartPole-v0) and 100 (Acrobot-v1) instead of 1 and 250"
    where: {group=CartPole-v0: {dqn.target_every: 500}, group=Acrobot-v1: {dqn.target_every: 100}}
    only: ["qubits=2,4,6,8"]
  uqc_C1000:
    study: qubit_scaling
    about: "Table 5's target period C = 1000 on both environments instead of 1 and 250"
    set: {dqn.target_every: 1000}
    only: ["qubits=2,4,6,8"]
  uqc_C2500:
    study: qubit_scaling
    about: "Table 5's target period C = 2500 on both environments instead of 1 and 250"
    set: {dqn.target_every: 2500}
    only: ["qubits=2,4,6,8"]
  uqc_C5000:
    study: qubit_scaling
    about: "Table 5's target period C = 5000 (Acrobot-v1) instead of 250"
    set: {dqn.target_every: 5000}
    only: [group=Acrobot-v1, "qubits=2,4,6,8"]
  entanglement_C500_100:
    study: entanglement
    about: "Table 4's target period C = 500 (CartPole-v0) and 100 (Acrobot-v1) instead of 1 and 250"
    where: {group=CartPole-v0: {dqn.target_every: 500}, group=Acrobot-v1: {dqn.target_every: 100}}
    only: ["qubits=2,4"]
  entanglement_C1000:
    study: entanglement
    about: "Table 4's target period C = 1000 on both environments instead of 1 and 250"
    set: {dqn.target_every: 1000}
    only: ["qubits=2,4"]
  entanglement_C2500:
    study: entanglement
    about: "Table 4's target period C = 2500 on both environments instead of 1 and 250"
    set: {dqn.target_every: 2500}
    only: ["qubits=2,4"]
  entanglement_C5000:
    study: entanglement
    about: "Table 4's target period C = 5000 (Acrobot-v1) instead of 250"
    set: {dqn.target_every: 5000}
    only: [group=Acrobot-v1, "qubits=2,4"]
  seed_1_entanglement:
    study: entanglement
    about: "a second master seed (seed 1), everything else equal"
    set: {seed: 1}
    pool: true
profiles:
  paper: {}
  quick: {}
  smoke:  # one variant of each kind of change: a seed pooled, a choice, more agents, a per-run change, each study kind
    variants: [seed_1, truncation, agents_23, observables, seed_1_plateau, data_seed_1]
