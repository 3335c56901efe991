"""Analyses over a trained run: saliency, attention, feature distances, embeddings, retrieval, robustness.

Depends on ``atloc``; never imports ``views`` or ``app`` (docs/design.md §1).
"""
