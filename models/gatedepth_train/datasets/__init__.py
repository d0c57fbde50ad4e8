"""Data sources: Gated2Depth-layout datasets on disk (simulated or real, labelled or not)."""

from .gated_dataset import GatedDataset, read_ids

__all__ = ["GatedDataset", "read_ids"]
