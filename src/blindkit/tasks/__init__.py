"""LightningModules: thin tasks that own losses, metrics, optimisers and logging."""

from blindkit.tasks.base import NonFiniteLossError, VQTaskBase, default_optimizer
from blindkit.tasks.blind import BlindTask
from blindkit.tasks.vqvae import VQVAETask

__all__ = ["BlindTask", "NonFiniteLossError", "VQTaskBase", "VQVAETask", "default_optimizer"]
