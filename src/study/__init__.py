"""qrl-study: reproduce VQC-based DQN with data re-uploading (Coelho, Sequeira, Santos)."""
__version__ = "0.1.0"
