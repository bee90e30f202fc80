# Fig. 10 and 11 / Table 7: make_classification with n features, Skolik re-uploading vs
# full-encoding UQC on n qubits, 10 models each, n = 2..12 (docs/study.md#s8), under both data settings.
kind: supervised
description: "Supervised make_classification: Skolik re-uploading vs full-encoding UQC, n = 2..12 (Fig. 10, 11)"
defaults:
  models: 10
  seed: 0
  n_layers: 5
  batch_size: 32
  n_samples: 500
  epochs: 50
  qubits: [2, 4, 6, 8, 10, 12]
groups:
  make_classification:
    vary:  # one run per family, so that the two train in parallel
      family:
        - {label: skolik_reuploading, set: {families: [skolik_reuploading]}}
        - {label: uqc_full, set: {families: [uqc_full]}}
      # The paper does not say how make_classification was set up: claim 10 is judged under the sklearn
      # default (two informative features) and with every feature informative, each its own rows.
      informative: [two, all]
      # Five datasets per n, so that claim 10's intervals hold the data's variance beside the models'
      # (docs/study.md#s9-judging); dataset 0 is the master seed's, the one the figures show.
      data_seed: &datasets
        - {label: "0", set: {}}
        - {label: "1", set: {data_seed: 1}}
        - {label: "2", set: {data_seed: 2}}
        - {label: "3", set: {data_seed: 3}}
        - {label: "4", set: {data_seed: 4}}
profiles:
  paper: {}
  quick:
    defaults: {models: 3, epochs: 8}
    groups: {make_classification: {vary: {data_seed: [{label: "0", set: {}}]}}}
  smoke:
    defaults: {models: 2, epochs: 2, n_samples: 100, qubits: [2, 4]}
    groups: {make_classification: {vary: {data_seed: [{label: "0", set: {}}]}}}
