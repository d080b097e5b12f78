"""Lowest layer: checkpoints, the folder lock and safe file writes, timing, torch.distributed, seeds, statistics, the typed results document, the TensorBoard mirror."""
