"""Torch agents for RecallGrid (install the ``baselines`` extra).

- :mod:`baselines.methods`: the paper's eight methods (Tables 1-4) as named configs, and
  :class:`~baselines.methods.TrainConfig`, the config of one training run;
- :mod:`baselines.train`: training a hierarchical DQN method (``recallgrid train METHOD``);
- :mod:`baselines.rl2`: the RL² agent, a GRU policy trained with PPO (``recallgrid train rl2``);
- :mod:`baselines.checkpoints`: safetensors checkpoints, which the scorer loads as submissions;
- :mod:`baselines.agent`, :mod:`~baselines.features`, :mod:`~baselines.networks`,
  :mod:`~baselines.transitions`, :mod:`~baselines.replay`, :mod:`~baselines.maps`: the parts;
- :mod:`baselines.bc_dataset`: a torch ``Dataset`` over an expert dataset, for your own BC.
"""
