"""The trainers: one module per run kind family (DQN and its packs, barren plateau, supervised), each
with its typed config, its training code and its :class:`study.records.kinds.RunKind` object."""
