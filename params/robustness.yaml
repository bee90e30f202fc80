# Robustness (docs/study.md#s11): each variant reruns one paper study under the same profile with one change,
# beside that study's own runs, and the robustness notebook sets their verdicts side by side.
description: "Robustness: the paper's verdicts under a second seed and under the choices the paper leaves open"
variants:
  seed_1:
    study: target_period
    about: "a second master seed (seed 1), everything else equal"
    set: {seed: 1}
  truncation:
    study: scaling_ablation
    about: "time-limit truncation bootstrapped (the modern DQN reading; the authors' gym made it terminal)"
    set: {dqn.bootstrap_truncation: true}
    only: [group=CartPole-v0, output_scaling=True]  # the four CartPole models that learn: only they reach the limit
profiles:
  paper: {}
  quick: {}
  smoke: {}
