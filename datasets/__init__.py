"""Dataset cards and metadata, shipped inside the wheel as ``benchmark.dataset_cards``."""
