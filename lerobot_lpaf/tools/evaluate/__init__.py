"""Evaluation: ``lpaf-sweep`` (camera grid and remounts), ``lpaf-offline-error``, ``lpaf-heatmap`` and the rollout helper."""
