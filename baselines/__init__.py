"""Torch agents for RecallGrid (install the ``baselines`` extra).

The paper's hierarchical DQN methods are not implemented yet; this package holds the pieces that
exist: a behavioural-cloning ``Dataset`` over the expert datasets (``baselines.bc_dataset``).
"""
